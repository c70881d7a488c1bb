"""The robot file reader's vocabulary: where in the file a value is (:class:`_Where`, for error
messages naming the file, chain, element and key), numbers, matrices and names read with their
checks, and the TRANSFORM syntax (:func:`parse_transform`)."""

from __future__ import annotations

import difflib
import math
import re

import numpy as np

from .._util.checks import short_repr
from .._util.numbers import ANGLE, FLOAT, FLOAT_MAX, MAX_NUMBER_TEXT
from .._util.yamlio import MAX_DEPTH, OutOfRange, literal
from ..errors import ModelError, PkmstiffError, RobotFileError
from ..transforms import AXES, elementary


class _Where:
    """The place in the file being read, to build error messages."""

    def __init__(self, file, chain=None, element=None, key=None):
        self.file, self.chain, self.element, self.key = file, chain, element, key

    def at(self, key=None, element=None, chain=None) -> "_Where":
        return _Where(self.file, chain if chain is not None else self.chain,
                      element if element is not None else self.element,
                      key if key is not None else self.key)

    def error(self, message) -> RobotFileError:
        return RobotFileError(message, file=self.file, chain=self.chain, element=self.element,
                              key=self.key)


# -- scalars and matrices -------------------------------------------------------------------------
def _got(value) -> str:
    """A user's value as error messages echo it: bounded, and a YAML null said in words."""
    if value is None:
        return "an empty value (null)"
    return short_repr(value)


def _kind_of(value) -> str:
    """What a value is, for "expected a mapping, got ..." messages: its type and a bounded repr
    (``float 1000.0``, ``list [1, 2]``), a YAML null in words."""
    if value is None:
        return "an empty value (null)"
    return f"{type(value).__name__} {short_repr(value, 60)}"


#: the largest magnitude of a length (a transform's translation, a DH table's a and d): the model
#: multiplies two lengths (a moment arm by the length scale L that weighs rotations against
#: translations in the Jacobian, and the translational compliance has length^2 entries), so a
#: length beyond sqrt(float64 max) ~ 1.34e154 overflows whatever else the file holds
MAX_LENGTH = math.sqrt(FLOAT_MAX)


def _check_length(value: float, where: _Where, what: str) -> float:
    """``value`` if its magnitude is at most :data:`MAX_LENGTH`, else an error at ``where``
    naming ``what`` (e.g. ``tx``)."""
    if abs(value) > MAX_LENGTH:
        raise where.error(
            f"{what} = {value:.6g} is too large a length: the model multiplies two lengths (a "
            "moment arm by the length scale that weighs rotations), so a length's magnitude must "
            f"be below sqrt(float64 max) = {MAX_LENGTH:.4g}; check the value and the length unit")
    return value


def _out_of_range(text: str, where: _Where) -> RobotFileError:
    return where.error(f"the number {text} is out of the float range (a number's magnitude must be "
                       f"below about {FLOAT_MAX:.3g})")


def _number(value, where: _Where, *, positive=False, angle=False) -> float:
    if isinstance(value, str) and len(value) <= MAX_NUMBER_TEXT and FLOAT.match(value):
        text, value = value, float(value)  # e.g. 7e4, which YAML 1.1 reads as a string
        if math.isinf(value):
            raise _out_of_range(literal(text), where)
    if isinstance(value, str) and angle:
        m = ANGLE.match(value) if len(value) <= MAX_NUMBER_TEXT else None
        if not m:
            raise where.error(f"cannot read angle {short_repr(value)}; write a number in rad or e.g. "
                              "'90deg'")
        v = float(m.group(1))
        if math.isinf(v):
            raise _out_of_range(literal(m.group(1)), where)
        value = np.deg2rad(v) if m.group(2) == "deg" else v
    if isinstance(value, OutOfRange):
        raise _out_of_range(value.text, where)
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        kind = "an angle (number in rad or e.g. '90deg')" if angle else "a number"
        raise where.error(f"expected {kind}, got {_got(value)}")
    try:
        value = float(value)
    except OverflowError:  # an integer of more than 308 digits (at most 4,300: see _construct_int)
        raise _out_of_range(f"<integer of {len(str(abs(value)))} digits>", where) from None
    if not np.isfinite(value):
        raise where.error(f"expected a finite number, got {value!r}")
    if positive and value <= 0:
        raise where.error(f"must be positive, got {value!r}")
    return value


def _matrix(value, shape, where: _Where) -> np.ndarray:
    rows = value if isinstance(value, list) else None
    if rows is None or len(rows) != shape[0] or any(not isinstance(r, list) or len(r) != shape[1]
                                                     for r in rows):
        if rows is None:
            got = _kind_of(value)
        elif not all(isinstance(r, list) for r in rows):
            got = f"a list of {len(rows)} items that are not all rows (lists of numbers)"
        elif len(rows) > 12:
            got = f"{len(rows)} rows"
        else:
            got = f"{len(rows)} rows of lengths {[len(r) for r in rows]}"
        raise where.error(f"expected a {shape[0]}x{shape[1]} matrix (list of {shape[0]} rows of "
                          f"{shape[1]} numbers), got {got}")
    return np.array([[_number(v, where) for v in r] for r in rows])


def _spd(M: np.ndarray, where: _Where, what: str) -> np.ndarray:
    """Check symmetry (relative to the diagonal) and positive definiteness; return symmetrized."""
    d = np.sqrt(np.abs(np.diag(M)))
    scale = np.outer(d, d)
    scale[scale == 0] = 1.0
    with np.errstate(over="ignore", invalid="ignore"):
        asym = np.abs(M - M.T) / scale  # inf where M - M.T overflows: asymmetric then
    if asym.max() > 1e-9:
        i, j = np.unravel_index(np.argmax(asym), asym.shape)
        raise where.error(f"{what} must be symmetric; element [{i}][{j}] = {M[i, j]:.6g} but "
                          f"[{j}][{i}] = {M[j, i]:.6g}")
    M = 0.5 * (M + M.T)
    if np.any(np.diag(M) <= 0):
        raise where.error(f"{what} must be positive definite; its diagonal has non-positive "
                          f"entries {np.diag(M).tolist()}")
    with np.errstate(over="ignore"):
        Ms = M / np.outer(d, d)
    if not np.isfinite(Ms).all():
        # an entry overflowed when scaled by the diagonal (eigvalsh would turn it into NaN): a
        # positive definite matrix scaled by its diagonal has |entries| <= 1, so this one is not
        i, j = np.unravel_index(np.argmax(~np.isfinite(Ms)), Ms.shape)
        raise where.error(f"{what} must be positive definite; its element [{i}][{j}] = "
                          f"{M[i, j]:.6g} exceeds sqrt([{i}][{i}] [{j}][{j}]) = "
                          f"{np.sqrt(M[i, i]) * np.sqrt(M[j, j]):.6g}")
    try:
        eig = np.linalg.eigvalsh(Ms)
    except np.linalg.LinAlgError:
        eig = np.array([np.nan])
    if not eig[0] > 1e-12 * eig[-1]:
        raise where.error(f"{what} must be positive definite; its smallest eigenvalue (after "
                          f"scaling by the diagonal) is {eig[0]:.3g}")
    return M


def _usable_stiffness(K: np.ndarray, where: _Where, what: str, compliance_known=False) -> np.ndarray:
    """Check that a computed 6x6 stiffness (from a beam, multibeam, compliance, scale) is finite and
    can be factored (Cholesky) and, unless its finite compliance is known, inverted in floating
    point, as the model will; extreme but finite inputs (E: 5e-324, a length of 1e300) would
    otherwise give NaN or a LinAlgError later."""
    problem = None
    if not np.isfinite(K).all():
        problem = "is not finite (a value overflowed or underflowed the float range)"
    else:
        try:
            L = np.linalg.cholesky(K)
            if not compliance_known:
                Li = np.linalg.inv(L)
                if not np.isfinite(Li.T @ Li).all():
                    problem = "has an inverse (compliance) that overflows the float range"
        except np.linalg.LinAlgError:
            problem = "is not numerically positive definite (its Cholesky factorisation fails)"
    if problem:
        d = np.abs(np.diag(K))
        span = f"; its diagonal spans {d.min():.3g} to {d.max():.3g}" if np.isfinite(d).all() else ""
        raise where.error(f"{what} {problem}{span}: check the values it comes from for extreme "
                          "magnitudes")
    return K


def _mapping(value, where: _Where, what: str) -> dict:
    if not isinstance(value, dict):
        raise where.error(f"{what} must be a mapping (key: value), got {_kind_of(value)}")
    return value


def _name(key) -> str:
    """A user's key (a name) as it appears in a dotted key path: bounded."""
    text = key if isinstance(key, str) else short_repr(key, 60)
    return text if len(text) <= 60 else text[:57] + "..."


def _label(name) -> str:
    """A user's name quoted for a message (``'leg'``), bounded."""
    return repr(name) if isinstance(name, str) and len(name) <= 60 else short_repr(name, 60)


def _names(names, limit: int = 12) -> str:
    """``a, b, c`` for a message, at most ``limit`` names (a file may define 100,000 springs)."""
    names = list(names)
    shown = ", ".join(_name(n) for n in names[:limit])
    if len(names) > limit:
        shown += f", ... ({len(names)} in all)"
    return shown or "(none)"


def _unknown_name(value, defined, what: str) -> str:
    """"unknown spring 'lge'; defined springs: foot, leg", bounded."""
    return f"unknown {what} {_got(value)}; defined {what}s: {_names(defined)}"


def _known_keys(data: dict, allowed, where: _Where, what: str):
    unknown = [k for k in data if k not in allowed]
    if unknown:
        key = f"{where.key}.{_name(unknown[0])}" if where.key else _name(unknown[0])
        names = []
        for k in unknown[:6]:
            close = (difflib.get_close_matches(k, sorted(allowed), n=1)
                     if isinstance(k, str) and len(k) <= 60 else None)
            names.append(f"{short_repr(k, 60)} (did you mean {close[0]!r}?)" if close
                         else short_repr(k, 60))
        if len(unknown) > 6:
            names.append(f"... ({len(unknown)} in all)")
        s = "s" if len(unknown) > 1 else ""
        raise where.at(key=key).error(
            f"unknown key{s} {', '.join(names)} in {what}; allowed keys: {', '.join(sorted(allowed))}")


# -- transforms -----------------------------------------------------------------------------------
def parse_transform(value, where: _Where | None = None, _depth: int = 0) -> np.ndarray:
    """A TRANSFORM: ``{tx: 1.0}``, a list of such one-key mappings (left to right), ``{matrix: 4x4}``,
    ``[]`` or null (identity). Returns a 4x4 rigid transform."""
    where = where or _Where(None)
    if value is None:
        return np.eye(4)
    if isinstance(value, list):
        if _depth >= MAX_DEPTH:  # lists of lists of ops (aliases of op lists); a dict may be deeper
            raise where.error(f"transform lists are nested more than {MAX_DEPTH} deep")
        T = np.eye(4)
        for i, op in enumerate(value):
            T = T @ parse_transform(op, where.at(key=f"{where.key}[{i}]" if where.key else f"[{i}]"),
                                    _depth + 1)
        return T
    if not isinstance(value, dict) or len(value) != 1:
        raise where.error("a transform is one mapping like {tx: 10.0} or {rz: '90deg'} or "
                          "{matrix: [[..4 rows..]]}, or a list of them applied left to right; got "
                          f"{_got(value)}")
    (op, arg), = value.items()
    if op == "matrix":
        T = _matrix(arg, (4, 4), where)
        R = T[:3, :3]
        problem = None
        if not np.allclose(T[3], [0, 0, 0, 1], atol=1e-12):
            problem = f"its last row is {T[3].tolist()}, not [0, 0, 0, 1]"
        elif not np.allclose(R.T @ R, np.eye(3), atol=1e-9):
            problem = ("its upper-left 3x3 block is not orthonormal (max |R^T R - I| = "
                       f"{np.abs(R.T @ R - np.eye(3)).max():.3g}; write rotations to at least 9 digits)")
        elif np.linalg.det(R) <= 0:
            problem = "its rotation block has determinant -1 (a reflection)"
        if problem:
            raise where.error("matrix must be a rigid transform (orthonormal rotation with "
                              f"determinant +1 and last row [0, 0, 0, 1]): {problem}")
        for i in range(3):
            _check_length(T[i, 3], _sub(where, "matrix"), f"the matrix's translation [{i}][3]")
        return T
    if op not in AXES:
        raise where.error(f"unknown transform {short_repr(op, 60)}; expected one of "
                          f"{', '.join(AXES)} or matrix")
    a = AXES.index(op)
    v = _number(arg, where, angle=a >= 3)
    if a < 3:   # a translation: a length
        _check_length(v, _sub(where, op), op)
    return elementary(a, v)




def _sub(where: _Where, name: str) -> _Where:
    """``where`` one key deeper: ``fixed`` -> ``fixed.tz``, ``fixed[1]`` -> ``fixed[1].tz``."""
    return where.at(key=f"{where.key}.{name}" if where.key else name)


def _axis(value, where: _Where) -> str:
    if not isinstance(value, str) or value not in AXES:
        raise where.error(f"unknown axis {_got(value)}; expected one of {', '.join(AXES)}")
    return value


def _reason(exc: BaseException) -> str:
    """The message of an error raised by the model or link code, without its own place prefix
    (``chain 'x', element 5: ``; the reader names the place itself), on one line."""
    text = exc.reason if isinstance(exc, ModelError) else str(exc)
    text = re.sub(r"^chain .*?, element \d+(, key '[^']*')?: ", "", " ".join(text.split()))
    if isinstance(exc, OverflowError):  # math on Python floats: "(34, 'Numerical result ...')"
        text = "a result overflows the float range"
    if isinstance(exc, (np.linalg.LinAlgError, ArithmeticError)) and not isinstance(
            exc, PkmstiffError):  # numpy's "Singular matrix", "SVD did not converge", ...
        text = f"{text} ({type(exc).__name__}); check its values for extreme magnitudes"
    return text

