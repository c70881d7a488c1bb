"""The ``pkmstiff`` command: argument parsing and printing only; every result comes from the library.

One module per command (:mod:`.analyze`, :mod:`.draw`, :mod:`.map`, :mod:`.fea` for ``link-fea``,
:mod:`.identify` for ``identify`` and ``fit-actuator``, :mod:`.sweep`, :mod:`.report`,
:mod:`.paper`, :mod:`.compile`, :mod:`.compensate`), each with a ``register(subparsers)`` that adds its subcommand and a function that
runs it; what they share is in :mod:`._common`. A command imports its heavy modules only when it
runs, so that ``pkmstiff --help`` stays fast.

Errors of the library (:class:`pkmstiff.PkmstiffError`) are printed as one line, without a
traceback, and the command exits with status 2 (bad input, :data:`EXIT_INPUT`; argparse's usage errors too)
or 3 (numerical failure, :data:`EXIT_NUMERICAL`); a map or sweep stopped by Ctrl-C exits with 130
(:data:`EXIT_INTERRUPTED`) after writing what it finished.
"""

from __future__ import annotations

import argparse
import sys
import warnings

from .. import __version__
from ..errors import ConvergenceError, NumericalError, PkmstiffError, PkmstiffWarning
from . import analyze, compensate, draw, fea, identify, paper, report, sweep
from . import compile as compile_command
from . import map as map_command
from ._common import (EXIT_INPUT, EXIT_INTERRUPTED, EXIT_NUMERICAL, EXIT_OK,
                      accept_negative_numbers, error)

__all__ = ["main", "build_parser", "EXIT_OK", "EXIT_INPUT", "EXIT_NUMERICAL", "EXIT_INTERRUPTED"]

#: the commands' modules, in the order of ``pkmstiff --help``
_COMMANDS = (analyze, draw, compensate, fea, identify, map_command, sweep, report, paper,
             compile_command)


def _show_warning(message, category, filename, lineno, file=None, line=None):
    """Our warnings as ``pkmstiff: warning: MESSAGE`` on stderr (no source line); others as
    Python prints them."""
    if issubclass(category, PkmstiffWarning):
        print(f"pkmstiff: warning: {message}", file=sys.stderr)
    else:
        sys.stderr.write(warnings.formatwarning(message, category, filename, lineno, line))


def build_parser() -> argparse.ArgumentParser:
    """The ``pkmstiff`` parser with every subcommand (each command's ``register``)."""
    parser = argparse.ArgumentParser(
        prog="pkmstiff",
        description="Stiffness analysis of parallel and serial manipulators (virtual joint method).")
    parser.add_argument("--version", action="version", version=f"pkmstiff {__version__}")
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    for command in _COMMANDS:
        command.register(sub)
    accept_negative_numbers(parser)
    return parser


def main(argv=None, out=None) -> int:
    """Entry point of the ``pkmstiff`` command; returns the exit status."""
    out = out or sys.stdout
    args = build_parser().parse_args(argv)
    try:
        with warnings.catch_warnings():
            warnings.showwarning = _show_warning
            return args.run(args, out)
    except BrokenPipeError:  # e.g. piped into `head`
        return EXIT_OK
    except (ConvergenceError, NumericalError) as exc:
        error(exc)
        return EXIT_NUMERICAL
    except PkmstiffError as exc:
        error(exc)
        return EXIT_INPUT
    except MemoryError:
        # last line of defence: every size the library can predict is checked before the work
        # starts (ResourceLimitError); this catches what could not be predicted
        error("out of memory: the problem is too large for this machine "
              "(use fewer points, a coarser mesh or smaller chunks)")
        return EXIT_INPUT
    except RecursionError:
        error("input nested too deeply to be read")
        return EXIT_INPUT
