"""Values of a study file as YAML 1.1 reads them: numbers (``7e4`` is a string to YAML 1.1, a number
here), vectors of numbers and mappings with a known set of keys. Every error is a
:class:`~pkmstiff.errors.StudyFileError` naming the study file and the key."""

from __future__ import annotations

import difflib
import math

import numpy as np

from .._util.numbers import FLOAT, MAX_NUMBER_TEXT
from ..errors import StudyFileError

__all__ = ["is_number", "numberish", "number", "vector", "known_keys"]


def is_number(v) -> bool:
    """An int or float (not a bool)."""
    return isinstance(v, (int, float)) and not isinstance(v, bool)


def numberish(v):
    """``v`` with number-looking strings (:data:`pkmstiff._util.numbers.FLOAT`) and ints turned into
    floats; any other value unchanged."""
    if isinstance(v, str) and len(v) <= MAX_NUMBER_TEXT and FLOAT.match(v):
        return float(v)
    if is_number(v):
        return float(v)
    return v


def number(v, file, key, *, positive=False, integer=False):
    """A finite number (a float, or an int with ``integer``) from a study value; ``positive``:
    > 0. A :class:`StudyFileError` naming ``file`` and ``key`` otherwise."""
    v = numberish(v)
    if not is_number(v) or not math.isfinite(v):
        raise StudyFileError(f"expected a finite number, got {v!r}", file=file, key=key)
    if integer and v != int(v):
        raise StudyFileError(f"expected an integer, got {v!r}", file=file, key=key)
    if positive and v <= 0:
        raise StudyFileError(f"must be positive, got {v!r}", file=file, key=key)
    return int(v) if integer else float(v)


def vector(v, n, file, key) -> np.ndarray:
    """A list of ``n`` finite numbers as a float array (n,); items named ``key[i]`` in errors."""
    if not isinstance(v, list) or len(v) != n:
        raise StudyFileError(f"expected a list of {n} numbers, got {v!r}", file=file, key=key)
    return np.array([number(x, file, f"{key}[{i}]") for i, x in enumerate(v)])


def known_keys(data, allowed, file, key, what) -> None:
    """Refuse a key of mapping ``data`` (``what``, at ``key``) not in ``allowed``, with a "did you
    mean" hint and the allowed keys."""
    unknown = [str(k) for k in data if k not in allowed]
    if unknown:
        k = unknown[0]
        close = difflib.get_close_matches(k, sorted(allowed), n=1)
        hint = f" (did you mean {close[0]!r}?)" if close else ""
        raise StudyFileError(f"unknown key {k!r}{hint} in {what}; allowed keys: "
                             f"{', '.join(sorted(allowed))}", file=file,
                             key=f"{key}.{k}" if key else k)
