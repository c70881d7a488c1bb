"""Argument checks shared by the library's entry points (leaf module: imports only ``errors``).

Every public function validates its plain arguments with these, so that a wrong type, range or
shape is an :class:`~pkmstiff.errors.InputError` naming the argument, never a builtin exception from
deep inside numpy, and never silently coerced (``steps=2.5`` is refused, not run as 2).
Messages echo a user's value through :func:`short_repr`, so that a huge or deeply nested value
(a YAML alias bomb, a 5,000-digit integer) cannot make the error message itself the problem.
"""

from __future__ import annotations

import math
import numbers

import numpy as np

from .errors import InputError

__all__ = ["short_repr", "positive_int", "finite_float", "positive_float", "choice", "finite_array"]

#: the most characters of a user's value that an error message echoes
REPR_LIMIT = 120


def short_repr(value, limit: int = REPR_LIMIT) -> str:
    """``repr(value)`` cut to about ``limit`` characters, safe on any value.

    Containers are summarised before they are printed (a 1,000-deep nested list or an alias bomb
    expanding to 10^7 items would take seconds and gigabytes to ``repr``); integers with more digits
    than Python will print say how many digits they have.
    """
    if isinstance(value, bool) or value is None:
        return repr(value)
    if isinstance(value, int):
        bits = value.bit_length()
        if bits > 3 * limit:  # repr would take ~bits*0.3 digits (and raise past 4,300)
            return f"<integer of about {int(bits * math.log10(2)) + 1} digits>"
    if isinstance(value, (list, tuple, dict, set)):
        text = _container_repr(value, limit, depth=3)
    elif isinstance(value, np.ndarray) and value.size > 64:
        text = f"<array of shape {value.shape}, dtype {value.dtype}>"
    else:
        try:
            text = repr(value)
        except Exception:  # noqa: BLE001 - a repr that fails must not hide the real error
            text = f"<{type(value).__name__}>"
    return text if len(text) <= limit else text[: limit - 3] + "..."


def _container_repr(value, limit, depth) -> str:
    """A bounded repr of nested lists/dicts: at most a few items per level and ``depth`` levels."""
    if not isinstance(value, (list, tuple, dict, set)):
        return short_repr(value, limit)
    open_, close = {list: "[]", tuple: "()", dict: "{}", set: "{}"}.get(type(value), "[]")
    if depth == 0:
        return f"{open_}...{close}" if len(value) else open_ + close
    items = list(value.items())[:6] if isinstance(value, dict) else list(value)[:6]
    if isinstance(value, dict):
        parts = [f"{short_repr(k, 30)}: {_container_repr(v, limit, depth - 1)}" for k, v in items]
    else:
        parts = [_container_repr(v, limit, depth - 1) for v in items]
    if len(value) > len(items):
        parts.append(f"... ({len(value)} items)")
    return open_ + ", ".join(parts) + close


def positive_int(value, name: str, *, maximum: int | None = None, minimum: int = 1) -> int:
    """``value`` as an int in [minimum, maximum]; bools, floats (even 2.0) and strings are refused."""
    if isinstance(value, bool) or not isinstance(value, numbers.Integral):
        raise InputError(f"{name} must be an integer, got {short_repr(value)}", argument=name)
    value = int(value)
    if value < minimum:
        raise InputError(f"{name} must be at least {minimum}, got {value}", argument=name)
    if maximum is not None and value > maximum:
        raise InputError(f"{name} must be at most {maximum}, got {value}", argument=name)
    return value


def finite_float(value, name: str) -> float:
    """``value`` as a finite float (real numbers only: no bools, strings or complex)."""
    if isinstance(value, bool) or not isinstance(value, numbers.Real):
        raise InputError(f"{name} must be a real number, got {short_repr(value)}", argument=name)
    try:
        v = float(value)
    except OverflowError:
        raise InputError(f"{name} is too large for a float: {short_repr(value)}",
                         argument=name) from None
    if not math.isfinite(v):
        raise InputError(f"{name} must be finite, got {v!r}", argument=name)
    return v


def positive_float(value, name: str) -> float:
    """``value`` as a finite float > 0."""
    v = finite_float(value, name)
    if v <= 0:
        raise InputError(f"{name} must be positive, got {v!r}", argument=name)
    return v


def choice(value, name: str, allowed) -> str:
    """``value`` if it is one of ``allowed`` (strings), else an error listing them."""
    allowed = tuple(allowed)
    if not isinstance(value, str) or value not in allowed:
        raise InputError(f"{name} must be one of {', '.join(map(repr, allowed))}, got "
                         f"{short_repr(value)}", argument=name)
    return value


def finite_array(value, name: str, *, last=None) -> np.ndarray:
    """``value`` as a float array (trailing shape ``last`` if given) with every entry finite.

    Non-numeric input, a wrong trailing shape and NaN/inf entries are errors naming ``name`` (and
    the first offending flat row, for a batch).
    """
    try:
        a = np.asarray(value, dtype=float)
    except (TypeError, ValueError, OverflowError):
        raise InputError(f"{name} must be an array of numbers, got {short_repr(value)}",
                         argument=name) from None
    if last is not None:
        last = tuple(last)
        if a.ndim < len(last) or a.shape[a.ndim - len(last):] != last:
            want = "(..., " + ", ".join(map(str, last)) + ")"
            raise InputError(f"{name} must have shape {want}, got {a.shape}", argument=name)
    if not np.isfinite(a).all():
        rows = _bad_rows(a, 0 if last is None else len(last))
        where = f" (row {rows[0]} of the flattened batch)" if rows is not None and len(rows) else ""
        raise InputError(f"{name} must be finite numbers; NaN or inf found{where}",
                         argument=name, rows=rows)
    return a


def _bad_rows(a, trailing):
    if trailing == 0 or a.ndim <= trailing:
        return None
    flat = a.reshape((-1,) + a.shape[a.ndim - trailing:])
    return np.flatnonzero(~np.isfinite(flat).reshape(len(flat), -1).all(axis=1))


def _read_int(path):
    try:
        with open(path, encoding="ascii") as fh:
            text = fh.read().strip()
    except (OSError, UnicodeDecodeError):
        return None
    return int(text) if text.isdigit() else None


def available_memory():
    """Bytes this process may still allocate, as far as the system says (None if unknown).

    The smallest of: the kernel's ``MemAvailable`` (/proc/meminfo), the room left under a cgroup
    memory limit (v2 ``memory.max``, v1 ``memory.limit_in_bytes``; containers, batch jobs) and
    under ``RLIMIT_AS`` / ``RLIMIT_DATA`` (``ulimit -v``). An estimate for refusing work that
    cannot fit before it starts, not a promise that smaller work will.
    """
    limits = []
    try:
        with open("/proc/meminfo", encoding="ascii") as fh:
            for line in fh:
                if line.startswith("MemAvailable:"):
                    limits.append(int(line.split()[1]) * 1024)
                    break
    except (OSError, ValueError, IndexError):
        pass
    for limit_file, usage_file in (("/sys/fs/cgroup/memory.max", "/sys/fs/cgroup/memory.current"),
                                   ("/sys/fs/cgroup/memory/memory.limit_in_bytes",
                                    "/sys/fs/cgroup/memory/memory.usage_in_bytes")):
        limit, usage = _read_int(limit_file), _read_int(usage_file)
        if limit is not None and usage is not None and limit < 1 << 60:
            limits.append(max(limit - usage, 0))
    try:
        import resource

        vm = 0
        with open("/proc/self/status", encoding="ascii") as fh:
            for line in fh:
                if line.startswith("VmSize:"):
                    vm = int(line.split()[1]) * 1024
        for which in (resource.RLIMIT_AS, getattr(resource, "RLIMIT_DATA", None)):
            if which is None:
                continue
            soft = resource.getrlimit(which)[0]
            if soft != resource.RLIM_INFINITY and soft > 0:
                limits.append(max(soft - vm, 0))
    except (ImportError, OSError, ValueError, IndexError):
        pass
    if not limits:
        import os

        try:
            limits.append(os.sysconf("SC_AVPHYS_PAGES") * os.sysconf("SC_PAGE_SIZE"))
        except (ValueError, OSError, AttributeError):
            return None
    return min(limits)


def format_bytes(n) -> str:
    """``1.23 GB`` style (powers of 1000), for estimates in error messages."""
    n = float(n)
    for unit in ("B", "kB", "MB", "GB", "TB", "PB"):
        if abs(n) < 1000 or unit == "PB":
            return f"{n:.0f} {unit}" if unit == "B" else f"{n:.3g} {unit}"
        n /= 1000
    return f"{n:.3g} PB"  # pragma: no cover
