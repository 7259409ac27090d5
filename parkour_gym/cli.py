"""What every command line of the project shares: errors are one line, ``prog: error: ...`` on
stderr with exit status 2, never a usage dump or a traceback; ``--import MODULE`` loads a system
of your own before any task or environment id is read (:meth:`ArgumentParser.add_import_option`,
:mod:`parkour_gym.plugins`); an option's value may start with a negative number (``--controls
-0.1,0.5``, ``--x0=-1,-0.5,1,1``, ``--options -1e-3``).

>>> parser = ArgumentParser(prog="demo")
>>> _ = parser.add_argument("--n", type=int)
>>> parser.parse_args(["--n", "x"])
Traceback (most recent call last):
SystemExit: 2
"""

from __future__ import annotations

import argparse
import functools
import math
import os
import re
import signal
import sys
from pathlib import Path

from parkour_gym.files import note_argument_inputs
from parkour_gym.plugins import SystemImportError, import_systems
from parkour_gym.tasks import env_task, task_entry, task_ids

#: What argparse takes for a value, not an option, though it starts with ``-``: a negative
#: number (``-1``, ``-.5``, ``-1e-3``) and anything after it (a comma list ``-0.1,0.5``).
#: Python 3.11's own matcher takes only ``-1`` and ``-1.5`` whole.
NEGATIVE_NUMBER = re.compile(r"^-\.?\d")


def fail(prog: str, message: str) -> None:
    """Print ``prog: error: message`` (its first line) on stderr and exit with status 2."""
    first = str(message).strip().splitlines()[0] if str(message).strip() else "invalid input"
    print(f"{prog}: error: {first}", file=sys.stderr)
    raise SystemExit(2)


#: The file of a run folder that holds its job's progress lines (:func:`progress_line`).
PROGRESS_LOG = "progress.log"


def progress_line(line: str, log: Path | None = None, echo: bool = True) -> None:
    """A long job's progress line: on stderr (with ``echo``; stdout stays the job's output, a
    ``--json`` object) and appended to ``log``, its run folder's :data:`PROGRESS_LOG` (one line
    per report: ``parkour-train``'s evaluations, ``parkour-plan``'s iterations)."""
    if echo:
        print(line, file=sys.stderr, flush=True)
    if log is not None:
        with open(log, "a") as fh:
            fh.write(line + "\n")


def scan_imports(argv: list[str]) -> list[str]:
    """The values of ``--import X`` and ``--import=X`` in ``argv`` (up to a ``--``), in order."""
    names = []
    i = 0
    while i < len(argv):
        arg = argv[i]
        if arg == "--":
            break
        if arg == "--import" and i + 1 < len(argv):
            names.append(argv[i + 1])
            i += 1
        elif arg.startswith("--import="):
            names.append(arg.partition("=")[2])
        i += 1
    return names


def task_id(text: str) -> str:
    """argparse type of a registered task id; the error names the known ones and ``--import``."""
    try:
        return task_entry(text).name
    except ValueError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None


def env_id(text: str) -> str:
    """argparse type of a registered environment id (:func:`parkour_gym.tasks.env_task`)."""
    try:
        env_task(text)
    except ValueError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None
    return text


def parameter_values(text: str) -> dict[str, float]:
    """argparse type of ``NAME=VALUE,...`` (``--world``, ``--model``, ``--parameter-noise``):
    ``{name: float}`` in the order given. Only the form is checked here (each item one ``=``
    between a name and a finite number, no name twice); the names and values are checked
    against each task's system before any work (:func:`parkour_gym.world.check_world`,
    :func:`~parkour_gym.world.check_parameter_noise`)."""
    out: dict[str, float] = {}
    for item in text.split(","):
        name, sep, value = (part.strip() for part in item.partition("="))
        if not sep or not name or not value:
            raise argparse.ArgumentTypeError(f"{item.strip()!r} is not NAME=VALUE (give e.g. m=1.3,g=9.81)")
        try:
            number = float(value)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{name}={value}: {value!r} is not a number") from None
        if not math.isfinite(number):
            raise argparse.ArgumentTypeError(f"{name}={value}: the value must be finite")
        if name in out:
            raise argparse.ArgumentTypeError(f"{name} is given twice in {text!r}")
        out[name] = number
    return out


def tasks_help() -> str:
    """``"a registered task: bounce, climb, ... (or your own: --import MODULE)"``, read now."""
    return f"a registered task: {', '.join(task_ids())} (or your own: --import MODULE)"


def console(main):
    """A command's ``main``, ended quietly when its reader closes the pipe (``parkour-plan --json |
    head``): exit status 141 (128 + SIGPIPE) and nothing on stderr, as ``cat`` does, never a
    ``BrokenPipeError`` traceback. Every console script's ``main`` is wrapped in it."""

    @functools.wraps(main)
    def run(*args, **kwargs):
        try:
            result = main(*args, **kwargs)
            sys.stdout.flush()
        except BrokenPipeError:
            # Python flushes stdout again at exit: point it at /dev/null first
            os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
            raise SystemExit(128 + signal.SIGPIPE) from None
        return result

    return run


#: A Sphinx role in a docstring (``:func:`~a.b.name```, ``:mod:`name```, ``:ref:`text <t>```).
_ROLE = re.compile(r":[a-z]+:`(~?)([^`<]*?)\s*(?:<[^>]*>)?`")

#: The one rule of every ``--force``, in every command's help.
FORCE_HELP = ("replace {what} if this project made it; never a folder (or dataset) it did not "
              "make, one a running command holds, or an input of this command")


def plain(text: str | None) -> str | None:
    """A docstring's text as ``--help`` prints it: Sphinx roles and double backquotes removed.

    >>> plain("``parkour-imitate``: see :func:`~agents.data.imitation.bc_from_dataset`")
    'parkour-imitate: see bc_from_dataset'
    """
    if text is None:
        return None
    text = _ROLE.sub(lambda m: m.group(2).rsplit(".", 1)[-1] if m.group(1) else m.group(2), text)
    return text.replace("``", "")


class HelpFormatter(argparse.HelpFormatter):
    """The project's ``--help``: the description as plain text (:func:`plain`), and every
    option's default said after its help, unless the help says it already or there is none
    (``None``, a flag's ``False``, an empty list)."""

    def _format_text(self, text):
        return super()._format_text(plain(text))

    def _get_help_string(self, action):
        text = action.help or ""
        default = action.default
        if ("default" in text or default in (None, False, argparse.SUPPRESS) or default == []
                or not action.option_strings or "%(default)" in text):
            return text
        shown = ",".join(map(str, default)) if isinstance(default, list | tuple) else default
        return f"{text} (default: {str(shown).replace('%', '%%')})"


class ArgumentParser(argparse.ArgumentParser):
    """``argparse.ArgumentParser`` whose errors are one line (:func:`fail`); ``--help`` still
    prints the usage, in the project's :class:`HelpFormatter`.

    A value may start with a negative number (:data:`NEGATIVE_NUMBER`), with or without ``=``:
    no option of the project's commands looks like one.

    >>> parser = ArgumentParser(prog="demo")
    >>> _ = parser.add_argument("--x0")
    >>> parser.parse_args(["--x0", "-1e-3,0.5"]).x0
    '-1e-3,0.5'
    """

    def __init__(self, *args, **kwargs):
        kwargs.setdefault("formatter_class", HelpFormatter)
        super().__init__(*args, **kwargs)
        self._negative_number_matcher = NEGATIVE_NUMBER
        self._imports = False
        self._outputs = {"out"}

    def add_import_option(self) -> None:
        """Add ``--import MODULE`` (repeatable, ``args.imports``): each module is imported
        (:func:`parkour_gym.plugins.import_systems`) before anything else is parsed, so that
        its tasks are known to every option and check; one that cannot be imported is the
        one-line error naming it."""
        self.add_argument("--import", dest="imports", metavar="MODULE", action="append", default=[],
                          help="import this module first (repeatable): your own system's, a dotted "
                          "name on sys.path or a .py file's path; its tasks register on import "
                          "(docs/systems.md)")
        self._imports = True

    def add_force_option(self, what: str = "--out", dest: str = "out") -> None:
        """Add ``--force`` with the one rule every command keeps (:data:`FORCE_HELP`,
        :func:`parkour_gym.files.check_output`); ``what`` names what it replaces, ``dest`` the
        option that names it (an output: not one of the command's inputs, :meth:`inputs`)."""
        self.add_argument("--force", action="store_true", help=FORCE_HELP.format(what=what))
        self._outputs.add(dest)

    def inputs(self, namespace) -> list[str]:
        """The existing paths the parsed command line names, its outputs (``--out``, the
        ``dest`` of :meth:`add_force_option`) aside: each value of an option that takes text or
        a path, and the part after ``=`` of a ``KEY=VALUE`` (``LABEL=FOLDER``) value. Every one
        is an input of the command: ``--force`` never deletes it
        (:func:`parkour_gym.files.note_argument_inputs`)."""
        found = []
        for action in self._actions:
            if (action.dest in self._outputs or action.choices is not None
                    or action.type not in (None, str, Path)):
                continue
            values = getattr(namespace, action.dest, None)
            for value in values if isinstance(values, list | tuple) else [values]:
                if not isinstance(value, str | Path):
                    continue
                for text in {str(value), str(value).partition("=")[2]}:
                    if text.strip() and os.path.lexists(text):
                        found.append(text)
        return found

    def parse_known_args(self, args=None, namespace=None):
        if self._imports:
            args = sys.argv[1:] if args is None else list(args)
            self._import(scan_imports(args))
        namespace, extras = super().parse_known_args(args, namespace)
        if self._imports:
            self._import(getattr(namespace, "imports", []))  # an abbreviation (--imp) too
        note_argument_inputs(self.inputs(namespace))
        return namespace, extras

    def _import(self, names: list[str]) -> None:
        try:
            import_systems(names)
        except SystemImportError as exc:
            fail(self.prog, str(exc))

    def error(self, message: str):
        fail(self.prog, f"{message} (see {self.prog} --help)")

