"""A command whose extra is missing says which extra in one line (exit 2), never a traceback:
when its module is imported, or (``parkour-imitate``, which imports torch and SB3 only to train,
so that ``--help`` answers without them) when it first needs the extra."""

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
    "sys.argv = [{prog!r}, *{args!r}]\n"
    "from agents import cli\n"
    "cli.{function}()\n"
)


@pytest.mark.parametrize(("function", "prog", "module", "extra", "args"), [
    ("train", "parkour-train", "yaml", "agents", ["--help"]),
    ("evaluate", "parkour-eval", "yaml", "agents", ["--help"]),
    ("compare", "parkour-compare", "yaml", "agents", ["--help"]),
    ("imitate", "parkour-imitate", "stable_baselines3", "agents", ["--out", "{out}"]),
    ("imitate", "parkour-imitate", "torch", "agents", ["--out", "{out}"]),
])
def test_missing_extra_is_one_line(tmp_path, function, prog, module, extra, args):
    out = tmp_path / "run"
    args = [a.format(out=out) for a in args]
    code = BLOCK.format(module=module, prog=prog, function=function, args=args)
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert proc.returncode == 2, proc.stderr
    assert proc.stderr.count("\n") == 1 and f"parkour-gym[{extra}]" in proc.stderr
    assert proc.stderr.startswith(f"{prog}: error:")
    assert not out.exists()  # refused before the run folder is made


def test_with_the_extras_the_command_runs():
    proc = subprocess.run([sys.executable, "-c", "import sys; sys.argv = ['parkour-eval', '--help']\n"
                           "from agents import cli; cli.evaluate()"], capture_output=True, text=True)
    assert proc.returncode == 0 and "usage: parkour-eval" in proc.stdout
