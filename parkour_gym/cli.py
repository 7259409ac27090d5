"""What every command line of the project shares: errors are one line, ``prog: error: ...`` on
stderr with exit status 2, never a usage dump or a traceback.

>>> parser = ArgumentParser(prog="demo")
>>> _ = parser.add_argument("--n", type=int)
>>> parser.parse_args(["--n", "x"])
Traceback (most recent call last):
SystemExit: 2
"""

from __future__ import annotations

import argparse
import sys


def fail(prog: str, message: str) -> None:
    """Print ``prog: error: message`` (its first line) on stderr and exit with status 2."""
    first = str(message).strip().splitlines()[0] if str(message).strip() else "invalid input"
    print(f"{prog}: error: {first}", file=sys.stderr)
    raise SystemExit(2)


class ArgumentParser(argparse.ArgumentParser):
    """``argparse.ArgumentParser`` whose errors are one line (:func:`fail`); ``--help`` still
    prints the usage."""

    def error(self, message: str):
        fail(self.prog, f"{message} (see {self.prog} --help)")
