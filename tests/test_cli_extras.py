"""A command whose extra is missing says which extra in one line (exit 2), never a traceback."""

from __future__ import annotations

import subprocess
import sys

import pytest

BLOCK = (
    "import builtins, sys\n"
    "real = builtins.__import__\n"
    "def fake(name, *args, **kwargs):\n"
    "    if name.split('.')[0] == {module!r}:\n"
    "        raise ModuleNotFoundError(f'No module named {{name!r}}', name=name)\n"
    "    return real(name, *args, **kwargs)\n"
    "builtins.__import__ = fake\n"
    "sys.argv = [{prog!r}, '--help']\n"
    "from agents import cli\n"
    "cli.{function}()\n"
)


@pytest.mark.parametrize(("function", "prog", "module", "extra"), [
    ("train", "parkour-train", "yaml", "agents"),
    ("evaluate", "parkour-eval", "yaml", "agents"),
    ("compare", "parkour-compare", "yaml", "agents"),
    ("imitate", "parkour-imitate", "stable_baselines3", "agents"),
])
def test_missing_extra_is_one_line(function, prog, module, extra):
    code = BLOCK.format(module=module, prog=prog, function=function)
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert proc.returncode == 2, proc.stderr
    assert proc.stderr.count("\n") == 1 and f"parkour-gym[{extra}]" in proc.stderr
    assert proc.stderr.startswith(f"{prog}: error:")


def test_with_the_extras_the_command_runs():
    proc = subprocess.run([sys.executable, "-c", "import sys; sys.argv = ['parkour-eval', '--help']\n"
                           "from agents import cli; cli.evaluate()"], capture_output=True, text=True)
    assert proc.returncode == 0 and "usage: parkour-eval" in proc.stdout
