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

from ..errors import InputError

__all__ = ["short_repr", "positive_int", "finite_float", "positive_float", "choice", "finite_array",
           "memory_room", "available_memory", "format_bytes"]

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


def _read_number(path):
    """The number a one-line system file holds (cgroup limits), None if absent or not a number."""
    try:
        with open(path) as fh:
            text = fh.read().strip()
    except OSError:
        return None
    try:
        return float(text)
    except ValueError:
        return None


def memory_room():
    """``(bytes, source)``: how much memory this process may still allocate, and where the figure
    comes from (``(inf, "unknown")`` where nothing can be read).

    The smallest of: the system's available memory (psutil where installed, else /proc/meminfo's
    MemAvailable, else ``os.sysconf``), the room left under a cgroup memory limit (v2 for the
    process's own group or the namespace root, else v1; containers, batch jobs), and the room left
    under an address-space limit (``ulimit -v``: RLIMIT_AS minus the process's virtual size). An
    estimate for refusing work that cannot fit before it starts, not a promise that smaller work
    will.
    """
    import os

    found = []
    try:
        import psutil

        found.append((float(psutil.virtual_memory().available), "available memory"))
    except Exception:  # noqa: BLE001 - psutil is optional
        try:
            with open("/proc/meminfo") as fh:
                for line in fh:
                    if line.startswith("MemAvailable:"):
                        found.append((float(line.split()[1]) * 1024, "available memory"))
                        break
        except (OSError, ValueError, IndexError):
            pass
        if not found:
            try:
                found.append((float(os.sysconf("SC_AVPHYS_PAGES") * os.sysconf("SC_PAGE_SIZE")),
                              "available memory"))
            except (ValueError, OSError, AttributeError):
                pass
    group = ""
    try:
        with open("/proc/self/cgroup") as fh:
            for line in fh:
                if line.startswith("0::"):
                    group = line[3:].strip().lstrip("/")
    except OSError:
        pass
    for base in dict.fromkeys([os.path.join("/sys/fs/cgroup", group), "/sys/fs/cgroup"]):
        limit = _read_number(os.path.join(base, "memory.max"))
        if limit is not None:
            used = _read_number(os.path.join(base, "memory.current")) or 0.0
            found.append((limit - used, "room under the container's memory limit"))
            break
    else:
        limit = _read_number("/sys/fs/cgroup/memory/memory.limit_in_bytes")
        if limit is not None and limit < 2.0**60:
            used = _read_number("/sys/fs/cgroup/memory/memory.usage_in_bytes") or 0.0
            found.append((limit - used, "room under the container's memory limit"))
    try:
        import resource

        soft = resource.getrlimit(resource.RLIMIT_AS)[0]
        if soft != resource.RLIM_INFINITY:
            with open("/proc/self/statm") as fh:
                size = float(fh.read().split()[0]) * os.sysconf("SC_PAGE_SIZE")
            found.append((soft - size, "room under the address-space limit (ulimit -v)"))
    except (ImportError, OSError, ValueError, AttributeError):
        pass
    if not found:
        return math.inf, "unknown"
    room, where = min(found)
    return max(room, 0.0), where


def available_memory():
    """Bytes this process may still allocate (:func:`memory_room`), None if unknown."""
    room, _ = memory_room()
    return None if math.isinf(room) else int(room)


def format_bytes(n) -> str:
    """``1.23 GB`` style (powers of 1000), for estimates in error messages."""
    n = float(n)
    for unit in ("B", "kB", "MB", "GB", "TB", "PB"):
        if abs(n) < 1000 or unit == "PB":
            return f"{n:.0f} {unit}" if unit == "B" else f"{n:.3g} {unit}"
        n /= 1000
    return f"{n:.3g} PB"  # pragma: no cover
