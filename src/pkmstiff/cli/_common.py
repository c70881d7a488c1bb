"""What the ``pkmstiff`` commands share: argparse types, negative numbers in argv, matrices as text,
JSON output, output-file checks and the one-line messages on stderr.

Light on purpose (argparse, numpy and :mod:`pkmstiff._util.checks` only): every command module
imports it when the parser is built, and ``pkmstiff --help`` must stay fast.
"""

from __future__ import annotations

import argparse
import os
import re
import sys
from pathlib import Path

import numpy as np

from .._util import checks, resultjson
from ..errors import InputError, PkmstiffError

__all__ = ["EXIT_OK", "EXIT_INPUT", "EXIT_NUMERICAL", "EXIT_INTERRUPTED",
           "finite", "angle", "joint_value", "integer", "positive_int", "positive_number",
           "accept_negative_numbers",
           "matrix_lines", "dump_json", "check_output", "write_output", "error", "note"]

#: exit statuses of ``pkmstiff`` (see :func:`pkmstiff.cli.main`): success; bad input (a usage
#: error, a library error on the input, work too large); a numerical failure (no convergence, an
#: unreachable pose, a singularity); stopped by Ctrl-C (map, sweep: what was finished is written)
EXIT_OK, EXIT_INPUT, EXIT_NUMERICAL, EXIT_INTERRUPTED = 0, 2, 3, 130


# -- argparse types: the checks of pkmstiff._util.checks, their errors as usage errors (exit 2) ----
def _usage(check, value, *args, message: str | None = None, **kw):
    """``check(value, "", *args, **kw)`` (a coercer of :mod:`pkmstiff._util.checks`), its
    :class:`~pkmstiff.errors.InputError` turned into the usage error that argparse prints after
    ``argument --OPTION:`` -- ``message``, or the check's own message (the argument's name left
    empty, as argparse names the option)."""
    try:
        return check(value, "", *args, **kw)
    except InputError as exc:
        raise argparse.ArgumentTypeError(message or str(exc).strip()) from None


def finite(text: str) -> float:
    """argparse type: a finite float (nan and inf are refused with a usage error)."""
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not a number: {text!r}") from None
    return _usage(checks.finite_float, value, message=f"must be a finite number, got {text!r}")


def angle(text: str) -> float:
    """argparse type: a finite angle in rad, written as a number (rad) or with its unit as in
    robot files (``10deg``, ``-45 deg``, ``1.5rad``)."""
    value, _ = joint_value(text)
    return value


def joint_value(text: str) -> tuple:
    """argparse type: a joint value, ``(value, is_angle)``: a finite number (``is_angle`` False:
    a length, or an angle in rad), or an angle with its unit (``10deg``, ``1.5rad``; the value in
    rad, ``is_angle`` True), so that the command can refuse a unit on a prismatic joint."""
    from .._util.numbers import ANGLE, MAX_NUMBER_TEXT

    m = ANGLE.match(text) if len(text) <= MAX_NUMBER_TEXT else None
    if m is None:
        try:
            float(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"not a number or an angle: {text[:40]!r} (write "
                                             "e.g. 1.5, 1.5rad or 90deg)") from None
        return finite(text), False      # nan and inf: finite's message
    value = finite(m.group(1))
    return (float(np.deg2rad(value)) if m.group(2) == "deg" else value), True


def integer(minimum: int = 1, maximum: int | None = None):
    """argparse type factory: an integer in [minimum, maximum] written in decimal digits; 0 or a
    negative count, 2.5, nan, 1e3 and numbers too long to read are usage errors (exit 2)."""
    def parse(text: str) -> int:
        digits = text.strip().lstrip("+-")
        if not digits.isdigit():
            raise argparse.ArgumentTypeError(f"not an integer: {text[:40]!r}")
        if len(digits) > 30:
            raise argparse.ArgumentTypeError(f"too large: an integer of {len(digits)} digits"
                                             + (f" (at most {maximum})" if maximum else ""))
        return _usage(checks.positive_int, int(text), minimum=minimum, maximum=maximum)

    parse.__name__ = "integer"
    return parse


#: argparse type: a count (an integer >= 1)
positive_int = integer(1)


def positive_number(unit: str):
    """argparse type factory: a finite number > 0 of ``unit`` (e.g. "seconds")."""
    def parse(text: str) -> float:
        return _usage(checks.positive_float, finite(text),
                      message=f"must be a positive number of {unit}, got {text!r}")

    parse.__name__ = f"number of {unit}"
    return parse


# -- argv ------------------------------------------------------------------------------------------
#: what argparse takes for a negative number rather than an option: with exponents (-1e3, -2.5E-4)
#: and angle units (-90deg, -1.5rad)
_NEGATIVE_NUMBER = re.compile(r"^-(?:\d+\.?\d*|\.\d+)(?:[eE][-+]?\d+)?(?:\s*(?:deg|rad))?$")


def accept_negative_numbers(parser) -> None:
    """Let every (sub)parser read ``-1e3`` as a number (argparse's own pattern knows only -12 and
    -1.5, so ``--wrench -1e3 0 0 0 0 0`` would fail with "expected 6 arguments")."""
    parser._negative_number_matcher = _NEGATIVE_NUMBER
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            for child in action.choices.values():
                accept_negative_numbers(child)


# -- output ----------------------------------------------------------------------------------------
def matrix_lines(M, scale=1.0, width=10, digits=4):
    """Rows of a matrix as text; entries below 1e-12 of the largest (round-off) print as 0."""
    M = np.asarray(M) * scale
    M = np.where(np.abs(M) < 1e-12 * np.abs(M).max(), 0.0, M)
    return ["  ".join(f"{v:{width}.{digits}g}" for v in row) for row in M]


def dump_json(doc, out) -> None:
    """``doc`` (JSON-ready, see :func:`pkmstiff._util.jsonconv.jsonable`) as indented JSON and a
    newline on the text stream ``out``: :func:`pkmstiff._util.resultjson.dumps`, the text the
    results' ``save`` writes."""
    out.write(resultjson.dumps(doc))


def check_output(path, what) -> None:
    """Fail before computing if ``path`` cannot be written (the file itself is written later)."""
    p = Path(path)
    parent = p.parent
    if p.is_dir():
        raise PkmstiffError(f"cannot write {what} {path}: it is a directory")
    if not parent.is_dir():
        raise PkmstiffError(f"cannot write {what} {path}: no directory {str(parent)!r}")
    if not os.access(parent, os.W_OK) or (p.exists() and not os.access(p, os.W_OK)):
        raise PkmstiffError(f"cannot write {what} {path}: permission denied")


def write_output(action, path, what) -> None:
    """``action(path)``, an operating-system error while writing reported as a one-line error."""
    try:
        action(path)
    except OSError as exc:
        raise PkmstiffError(f"cannot write {what} {path}: {exc.strerror or exc}") from None


def error(message) -> None:
    """``pkmstiff: error: MESSAGE`` on stderr: how every failed command ends."""
    print(f"pkmstiff: error: {message}", file=sys.stderr)


def note(message) -> None:
    """``pkmstiff: note: MESSAGE`` on stderr (a warning that does not stop the command)."""
    print(f"pkmstiff: note: {message}", file=sys.stderr)
