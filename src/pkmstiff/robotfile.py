"""Reader and validator of robot description files, format ``pkmstiff/1`` (YAML).

The format is documented in ``docs/robot-file.md``. Files are read with a safe YAML loader: nothing in
a file is executed. Every problem is reported as a :class:`RobotFileError` naming the file, the chain,
the element index (0-based, as in the ``elements:`` list) and the key.

Hostile or broken files are refused before they can cost much time or memory: a file is read in
bounded chunks up to :data:`MAX_FILE_BYTES` (devices such as ``/dev/zero`` are refused), lists and
mappings may nest at most :data:`MAX_DEPTH` levels (checked while composing, before any recursion
gets deep), YAML aliases may add at most :data:`MAX_ALIAS_EXPANSION` values to the document (an
"alias bomb" is refused as it is composed), a chain may have at most :data:`MAX_CHAIN_VARIABLES`
variables and all chains' model matrices at most :data:`MAX_MODEL_BYTES`. Error messages echo a
user's value through :func:`~pkmstiff._util.checks.short_repr`, so they stay short whatever the value.
"""

from __future__ import annotations

import difflib
import math
import re
from pathlib import Path

import numpy as np

from ._util.checks import short_repr
from ._util.numbers import ANGLE, FLOAT, FLOAT_MAX, MAX_NUMBER_TEXT
from ._util.yamlio import (MAX_ALIAS_EXPANSION, MAX_DEPTH, MAX_FILE_BYTES, OutOfRange, literal,
                           read_text, read_yaml)
from .errors import ChainRigidityError, ModelError, PkmstiffError, RobotFileError
from .links import sections as sec
from .links.beams import BEAM_MODELS, beam_compliance, shear_modulus
from .links.multibeam import BeamSegment, multibeam_compliance
from .model import ChainBuilder
from .robot import Robot
from .transforms import AXES, elementary

__all__ = ["load", "robot_from_dict", "read_robot_dict", "read_yaml", "read_text", "parse_transform",
           "FORMAT", "MAX_FILE_BYTES", "MAX_DEPTH", "MAX_ALIAS_EXPANSION", "MAX_CHAIN_VARIABLES",
           "MAX_MODEL_BYTES"]

FORMAT = "pkmstiff/1"

#: the most variables (joint and spring coordinates) of one chain: a chain's model matrices grow
#: with the square of this (a 6-dof spring element adds 6)
MAX_CHAIN_VARIABLES = 1000
#: the most memory that all chains' dense model matrices may take together (estimated before building)
MAX_MODEL_BYTES = 2**30

TOP_KEYS = {"format", "name", "description", "units", "materials", "springs", "chains"}
CHAIN_KEYS = {"name", "base", "elements", "tool"}
ELEMENT_KINDS = {
    # kind: (required modifiers, optional modifiers)
    "actuator": ({"stiffness"}, {"initial", "name"}),
    "fixed": (set(), set()),
    "spring": (set(), set()),
    "spring1": ({"stiffness"}, {"name"}),
    "passive": (set(), {"initial", "name"}),
    "parallelogram": (set(), {"initial", "name"}),
}
#: kind: (elementary ops, variables, spring variables) that an element adds to its chain
_ELEMENT_SIZE = {"actuator": (1, 2, 1), "fixed": (0, 0, 0), "spring": (6, 6, 6),
                 "spring1": (1, 1, 1), "parallelogram": (8, 7, 6)}
PARALLELOGRAM_KEYS = {"axis", "length", "width", "bar", "free_stiffness"}
SECTIONS = {
    # kind: (factory, required parameters, optional parameters)
    "circle": (sec.circle, ("diameter",), ()),
    "tube": (sec.tube, ("outer", "inner"), ()),
    "rectangle": (sec.rectangle, ("width", "height"), ()),
    "rectangular_tube": (sec.rectangular_tube, ("width", "height", "thickness"), ()),
    "i_section": (sec.i_section, ("width", "height", "flange", "web"), ()),
    "custom": (sec.custom, ("A", "Iy", "Iz", "J"), ("ky", "kz")),
}
BEAM_KEYS = {"length", "material", "section", "model", "rotation"}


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
        return T
    if op not in AXES:
        raise where.error(f"unknown transform {short_repr(op, 60)}; expected one of "
                          f"{', '.join(AXES)} or matrix")
    a = AXES.index(op)
    return elementary(a, _number(arg, where, angle=a >= 3))


# -- materials, springs ---------------------------------------------------------------------------
def _materials(data, where: _Where) -> dict:
    out = {}
    for name, m in _mapping(data, where, "materials").items():
        w = where.at(key=f"materials.{_name(name)}")
        m = _mapping(m, w, f"material {_label(name)}")
        _known_keys(m, {"E", "G", "nu"}, w, f"material {_label(name)}")
        if "E" not in m:
            raise w.error("material needs Young's modulus E and one of G or nu")
        E = _number(m["E"], w.at(key=f"{w.key}.E"), positive=True)
        if ("G" in m) == ("nu" in m):
            raise w.error("give exactly one of G (shear modulus) or nu (Poisson's ratio)")
        if "G" in m:
            G = _number(m["G"], w.at(key=f"{w.key}.G"), positive=True)
        else:
            nu = _number(m["nu"], w.at(key=f"{w.key}.nu"))
            if not -1.0 < nu < 0.5:
                raise w.at(key=f"{w.key}.nu").error(
                    f"Poisson's ratio must lie in (-1, 0.5), got {nu}")
            G = shear_modulus(E, nu)
        out[name] = (E, G)
    return out


def _section(data, where: _Where) -> sec.Section:
    if not isinstance(data, dict) or len(data) != 1:
        raise where.error(f"section must be one of {', '.join(SECTIONS)}, e.g. "
                          f"{{circle: {{diameter: 20}}}}; got {_got(data)}")
    (kind, params), = data.items()
    w = where.at(key=f"{where.key}.{_name(kind)}")
    if kind not in SECTIONS:
        raise w.error(f"unknown section {short_repr(kind, 60)}; expected one of "
                      f"{', '.join(SECTIONS)}")
    factory, names, optional = SECTIONS[kind]
    params = _mapping(params, w, f"section {kind}")
    _known_keys(params, set(names) | set(optional), w, f"section {kind}")
    missing = [n for n in names if n not in params]
    if missing:
        raise w.error(f"section {kind} needs {', '.join(names)}; missing {', '.join(missing)}")
    values = {n: _number(params[n], w.at(key=f"{w.key}.{n}")) for n in list(names) + list(optional)
              if n in params}
    try:
        return factory(**values)
    except (ValueError, ArithmeticError) as exc:
        given = ", ".join(f"{n} = {v:.6g}" for n, v in values.items())
        raise w.error(f"{_reason(exc)} (from {given})") from None


def _beam(data, materials, where: _Where) -> np.ndarray:
    """Tip compliance (6x6) of a ``beam`` spring."""
    data = _mapping(data, where, "beam")
    _known_keys(data, BEAM_KEYS, where, "beam")
    for k in ("length", "material", "section"):
        if k not in data:
            raise where.error(f"beam needs length, material and section; missing {k}")
    length = _number(data["length"], where.at(key=f"{where.key}.length"), positive=True)
    mat = data["material"]
    if not isinstance(mat, str):
        # a material is referred to by name; an inline {E: ..., G: ...} is not part of the format
        raise where.at(key=f"{where.key}.material").error(
            f"material must be the name of a material defined under materials: (a string), got "
            f"{_kind_of(mat)}; defined materials: {_names(materials)}")
    if mat not in materials:
        raise where.at(key=f"{where.key}.material").error(_unknown_name(mat, materials, "material"))
    E, G = materials[mat]
    section = _section(data["section"], where.at(key=f"{where.key}.section"))
    model = data.get("model", "euler-bernoulli")
    if not isinstance(model, str) or model not in BEAM_MODELS:
        raise where.at(key=f"{where.key}.model").error(
            f"unknown beam model {_got(model)}; expected one of {', '.join(BEAM_MODELS)}")
    rotation = _number(data.get("rotation", 0.0), where.at(key=f"{where.key}.rotation"), angle=True)
    try:
        C = beam_compliance(length, E, G, section, model=model, rotation=rotation)
    except (ValueError, ArithmeticError) as exc:
        raise where.error(_reason(exc)) from None
    if not np.isfinite(C).all():
        raise where.error(f"the beam's compliance is not finite (L = {length:.6g}, E = {E:.6g}, "
                          f"G = {G:.6g}, A = {section.A:.6g}, Iy = {section.Iy:.6g}, Iz = "
                          f"{section.Iz:.6g}, J = {section.J:.6g} overflow or underflow the float "
                          "range): check these for extreme magnitudes")
    return C


def _multibeam(data, materials, where: _Where) -> np.ndarray:
    """Compliance (6x6, link end frame) of a ``multibeam`` spring: a list of ``{beam: ...}`` and
    ``{fixed: TRANSFORM}`` items from the link's root to its end (paper section 4.2)."""
    if not isinstance(data, list) or not data:
        raise where.error("multibeam is a non-empty list of {beam: {...}} and {fixed: TRANSFORM} "
                          f"items, from the link's root to its end; got {_got(data)}")
    segments, before = [], np.eye(4)
    for i, item in enumerate(data):
        wi = where.at(key=f"{where.key}[{i}]")
        if not isinstance(item, dict) or len(item) != 1 or next(iter(item)) not in ("beam", "fixed"):
            raise wi.error("each multibeam item is {beam: {...}} or {fixed: TRANSFORM}, got "
                           f"{_got(item)}")
        (kind, value), = item.items()
        if kind == "fixed":
            before = before @ parse_transform(value, wi.at(key=f"{wi.key}.fixed"))
            continue
        wb = wi.at(key=f"{wi.key}.beam")
        C = _beam(value, materials, wb)
        segments.append(BeamSegment(_number(value["length"], wb, positive=True), C, before))
        before = np.eye(4)
    if not segments:
        raise where.error("multibeam needs at least one beam")
    try:
        C = multibeam_compliance(segments, after=before)[0]
    except (ValueError, ArithmeticError) as exc:
        raise where.error(_reason(exc)) from None
    if not np.isfinite(C).all():
        raise where.error("the multibeam's compliance is not finite (overflow): check its "
                          "segments' values for extreme magnitudes")
    return C


SPRING_KINDS = ("stiffness", "compliance", "beam", "multibeam", "file")


def _json_int(text: str):
    try:
        return int(text)
    except ValueError:  # more digits than Python converts
        return OutOfRange(text.startswith("-"), f"<integer of {len(text.lstrip('-'))} digits>")


def _json_float(text: str):
    value = float(text)
    return OutOfRange(value < 0, literal(text)) if math.isinf(value) else value


def _json_depth(text: str) -> int:
    """The deepest nesting of [ and { in JSON text, outside strings: vectorised, linear in the text
    (a quote is a string's end unless an odd number of backslashes precedes it)."""
    b = np.frombuffer(text.encode("utf-8"), dtype=np.uint8)
    if not len(b):
        return 0
    idx = np.arange(len(b))
    backslash = b == ord("\\")
    last_other = np.maximum.accumulate(np.where(backslash, -1, idx))  # last non-backslash <= i
    run = np.concatenate(([0], idx[:-1] - last_other[:-1]))  # backslashes just before i
    quote = (b == ord('"')) & (run % 2 == 0)
    outside = np.cumsum(quote) % 2 == 0  # not inside a string (closing quotes count as outside)
    step = np.zeros(len(b), dtype=np.int64)
    step[((b == ord("[")) | (b == ord("{"))) & outside] = 1
    step[((b == ord("]")) | (b == ord("}"))) & outside] = -1
    return int(np.cumsum(step).max())


def _spring_file(value, where: _Where) -> np.ndarray:
    """A 6x6 stiffness from a JSON file (e.g. written by ``pkmstiff link-fea --output``): its
    ``stiffness`` key, or the inverse of its ``compliance``. Relative paths are relative to the
    robot file's folder."""
    import json

    if not isinstance(value, str):
        raise where.error(f"file must be a path (string), got {_got(value)}")
    base = Path(where.file).parent if where.file else Path.cwd()
    path = (base / value) if not Path(value).is_absolute() else Path(value)
    shown = short_repr(str(path))
    text = read_text(path, f"spring file {shown}", lambda message, file=None: where.error(message),
                     hint="a spring file is a JSON text file")
    # json.loads recurses once per level (RecursionError at ~1,000); check before it does
    if _json_depth(text) > MAX_DEPTH:
        raise where.error(f"spring file {shown} is nested too deeply (more than {MAX_DEPTH} levels "
                          "of [ and {); a spring file holds a 6x6 matrix")
    try:
        doc = json.loads(text, parse_int=_json_int, parse_float=_json_float)
    except ValueError as exc:
        raise where.error(f"spring file {shown} is not valid JSON: {exc}") from None
    except RecursionError:  # not reached after the depth check; a last line of defence
        raise where.error(f"spring file {shown} is nested too deeply") from None
    if not isinstance(doc, dict) or not ({"stiffness", "compliance"} & set(doc)):
        raise where.error(f"spring file {shown} needs a 'stiffness' or 'compliance' 6x6 matrix")
    kind = "stiffness" if "stiffness" in doc else "compliance"
    M = _spd(_matrix(doc[kind], (6, 6), where), where, f"{kind} matrix of {shown}")
    return M if kind == "stiffness" else _inverse(M, where, f"the compliance matrix of {shown}")


def _inverse(M, where: _Where, what: str) -> np.ndarray:
    try:
        K = np.linalg.inv(M)
    except np.linalg.LinAlgError:
        raise where.error(f"{what} cannot be inverted in floating point (numerically singular): "
                          "check the values it comes from for extreme magnitudes") from None
    if not np.isfinite(K).all():
        raise where.error(f"{what} has an inverse that overflows the float range: check the values "
                          "it comes from for extreme magnitudes")
    return K


def _spring(name, s, materials, where: _Where) -> np.ndarray:
    label = f"spring {_label(name)}"
    s = _mapping(s, where, label)
    _known_keys(s, set(SPRING_KINDS) | {"scale"}, where, label)
    kinds = [k for k in s if k in SPRING_KINDS]
    if len(kinds) != 1:
        raise where.error(f"a spring is given by exactly one of {', '.join(SPRING_KINDS)}; "
                          f"found {', '.join(kinds) or 'none'}")
    kind, value = kinds[0], s[kinds[0]]
    wk = where.at(key=f"{where.key}.{kind}")
    from_compliance = kind in ("beam", "multibeam", "compliance")  # a finite compliance, inverted
    if kind == "beam":
        K = _inverse(_beam(value, materials, wk), wk, "the beam's compliance")
    elif kind == "multibeam":
        K = _inverse(_multibeam(value, materials, wk), wk, "the multibeam's compliance")
    elif kind == "file":
        K = _spring_file(value, wk)
    else:
        M = _spd(_matrix(value, (6, 6), wk), wk, f"{kind} matrix")
        K = M if kind == "stiffness" else _inverse(M, wk, "the compliance matrix")
    if "scale" in s:
        scale = _number(s["scale"], where.at(key=f"{where.key}.scale"), positive=True)
        K = K * scale
        from_compliance = from_compliance and scale >= 1.0  # dividing a finite compliance by < 1
    K = 0.5 * (K + K.T)
    return _usable_stiffness(K, where, f"the stiffness of {label}", compliance_known=from_compliance)


def _springs(data, materials, where: _Where) -> dict:
    # numpy only warns on overflow; every result is checked, so its warnings would only be noise
    with np.errstate(all="ignore"):
        return {name: _spring(name, s, materials, where.at(key=f"springs.{_name(name)}"))
                for name, s in _mapping(data, where, "springs").items()}


# -- chains ---------------------------------------------------------------------------------------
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


def _element_key(data):
    if isinstance(data, dict):
        kinds = [k for k in data if k in ELEMENT_KINDS]
        if len(kinds) == 1:
            return kinds[0]
    return None


def _element(builder: ChainBuilder, data, springs, where: _Where):
    if not isinstance(data, dict):
        raise where.error(f"an element must be a mapping with one of the keys "
                          f"{', '.join(ELEMENT_KINDS)}, got {_got(data)}")
    kinds = [k for k in data if k in ELEMENT_KINDS]
    if len(kinds) != 1:
        unknown = [k for k in data if k not in ELEMENT_KINDS]
        hint = f" (unknown keys: {_names(unknown, 6)})" if unknown else ""
        raise where.error(f"an element needs exactly one of the keys {', '.join(ELEMENT_KINDS)}, "
                          f"found {', '.join(kinds) or 'none'}{hint}")
    kind = kinds[0]
    required, optional = ELEMENT_KINDS[kind]
    _known_keys(data, {kind} | required | optional, where, f"{kind} element")
    for r in required:
        if r not in data:
            raise where.at(key=r).error(f"{kind} element needs {r!r}")
    wk = where.at(key=kind)
    value = data[kind]
    name = data.get("name")
    if name is not None and not isinstance(name, str):
        raise where.at(key="name").error(f"name must be a string, got {_got(name)}")
    if kind == "fixed":
        builder.fixed(parse_transform(value, wk))
    elif kind == "actuator":
        axis = _axis(value, wk)
        k = _number(data["stiffness"], where.at(key="stiffness"), positive=True)
        q0 = _number(data.get("initial", 0.0), where.at(key="initial"), angle=axis[0] == "r")
        builder.actuator(axis, k, initial=q0, name=name)
    elif kind == "spring1":
        axis = _axis(value, wk)
        builder.spring1(axis, _number(data["stiffness"], where.at(key="stiffness"), positive=True),
                        name=name)
    elif kind == "spring":
        if not isinstance(value, str) or value not in springs:
            raise wk.error(_unknown_name(value, springs, "spring"))
        builder.spring(value, springs[value])
    elif kind == "passive":
        axes = value if isinstance(value, list) else [value]
        if not axes:
            raise wk.error("passive needs at least one axis")
        axes = [_axis(a, wk) for a in axes]
        init = data.get("initial", [0.0] * len(axes))
        init = init if isinstance(init, list) else [init]
        if len(init) != len(axes):
            raise where.at(key="initial").error(
                f"initial needs one value per passive axis ({len(axes)}), got {len(init)}")
        q0 = [_number(v, where.at(key="initial"), angle=a[0] == "r") for v, a in zip(init, axes)]
        builder.passive(axes, initial=q0, name=name)
    elif kind == "parallelogram":
        _parallelogram(builder, value, data, springs, name, where, wk)


def _parallelogram(builder, value, data, springs, name, where, wk):
    from .links.parallelogram import PARALLELOGRAM_AXES, parallelogram

    value = _mapping(value, wk, "parallelogram")
    _known_keys(value, PARALLELOGRAM_KEYS, wk, "parallelogram")
    for k in ("axis", "length", "width", "bar"):
        if k not in value:
            raise wk.error(f"parallelogram needs axis, length, width and bar; missing {k}")
    axis = value["axis"]
    if not isinstance(axis, str) or axis not in PARALLELOGRAM_AXES:
        raise wk.at(key="parallelogram.axis").error(
            f"parallelogram axis must be one of {', '.join(PARALLELOGRAM_AXES)}, got {_got(axis)}")
    bar = value["bar"]
    if not isinstance(bar, str) or bar not in springs:
        raise wk.at(key="parallelogram.bar").error(_unknown_name(bar, springs, "spring"))
    length = _number(value["length"], wk.at(key="parallelogram.length"), positive=True)
    width = _number(value["width"], wk.at(key="parallelogram.width"), positive=True)
    free = value.get("free_stiffness")
    if free is not None:
        free = _number(free, wk.at(key="parallelogram.free_stiffness"), positive=True)
    q0 = _number(data.get("initial", 0.0), where.at(key="initial"), angle=True)
    try:
        parallelogram(builder, axis, length, width, springs[bar], initial=q0, free_stiffness=free,
                      name=name or "parallelogram")
    except (ValueError, ArithmeticError) as exc:
        reason = _reason(exc)
        if "bar stiffness" in reason:  # the model's check of the bar's matrix
            raise wk.at(key="parallelogram.bar").error(f"{reason} (spring {short_repr(bar, 60)})"
                                                       ) from exc
        raise wk.error(f"cannot compute the parallelogram's stiffness: {reason}") from exc


def _chain_size(elements) -> tuple:
    """(elementary ops, variables, spring variables) that a chain's ``elements`` will have,
    estimated from the raw data before building (malformed elements count 0: building reports
    them)."""
    ops = n_vars = n_theta = 0
    for e in elements:
        if not isinstance(e, dict):
            continue
        for kind in e:
            if kind == "passive":
                k = len(e[kind]) if isinstance(e[kind], list) else 1
                ops, n_vars = ops + k, n_vars + k
            elif kind in _ELEMENT_SIZE:
                o, v, t = _ELEMENT_SIZE[kind]
                ops, n_vars, n_theta = ops + o, n_vars + v, n_theta + t
    return ops, n_vars, n_theta


def _model_bytes(ops: int, n_vars: int, n_theta: int) -> int:
    """Memory of a chain's dense model arrays (Chain: constants, incidence, spring K and C), plus
    about 500 bytes of Python objects per variable."""
    return 8 * (16 * (ops + 1) + ops * n_vars + 2 * n_theta**2) + 500 * n_vars


def _check_sizes(chains_data, source):
    """Refuse chains whose model would not fit before building any (a short file can describe a
    chain of 10^5 springs, whose dense matrices would take 10^11 bytes)."""
    total, largest = 0, None
    for i, c in enumerate(chains_data):
        if not isinstance(c, dict) or not isinstance(c.get("elements"), list):
            continue
        ops, n_vars, n_theta = _chain_size(c["elements"])
        name = c.get("name") if isinstance(c.get("name"), str) and c.get("name") else f"chains[{i}]"
        if n_vars > MAX_CHAIN_VARIABLES:
            raise _Where(source, chain=_name(name), key="elements").error(
                f"the chain would have {n_vars:,} variables (joint and spring coordinates; a 6-dof "
                f"spring adds 6), more than the limit of {MAX_CHAIN_VARIABLES:,}: its model "
                "matrices grow with the square of that number")
        size = _model_bytes(ops, n_vars, n_theta)
        total += size
        if largest is None or size > largest[0]:
            largest = (size, name, n_vars)
    if total > MAX_MODEL_BYTES:
        raise _Where(source, key="chains").error(
            f"the chains' model matrices would take about {total / 2**30:.1f} GiB, more than the "
            f"limit of {MAX_MODEL_BYTES / 2**30:.0f} GiB ({len(chains_data):,} chains; the largest, "
            f"{short_repr(largest[1], 60)}, has {largest[2]:,} variables)")


def _chain(data, springs, where: _Where):
    data = _mapping(data, where, "a chain")
    name = data.get("name")
    if not isinstance(name, str) or not name:
        got = "it has none" if name is None else f"got {_got(name)}"
        raise where.at(key="name").error(f"every chain needs a name (a non-empty string); {got}")
    w = where.at(chain=_name(name))
    _known_keys(data, CHAIN_KEYS, w, "a chain")
    elements = data.get("elements")
    if not isinstance(elements, list) or not elements:
        raise w.at(key="elements").error("a chain needs a non-empty list of elements, got "
                                         f"{_kind_of(elements)}")
    builder = ChainBuilder(name, parse_transform(data.get("base"), w.at(key="base")))
    for i, element in enumerate(elements):
        wi = w.at(element=i)
        try:
            _element(builder, element, springs, wi)
        except RobotFileError:
            raise
        except (ValueError, ArithmeticError) as exc:
            # ModelError/InputError of the model and link code, numpy's LinAlgError: give them
            # the file, the chain, the element and the key
            key = _element_key(element)
            raise (wi.at(key=key) if key else wi).error(_reason(exc)) from exc
    tool = parse_transform(data.get("tool"), w.at(key="tool"))
    try:
        chain = builder.build(tool=tool)
    except (ValueError, ArithmeticError) as exc:
        # the model inverts every spring (Cholesky); name the element whose spring fails
        element = _failing_spring(builder)
        wf = w if element is None else w.at(element=element, key=_element_key(elements[element]))
        raise wf.error(f"cannot build the chain's model: {_reason(exc)}") from exc
    if chain.n_vars == 0:
        raise w.error("chain has no joints or springs: it would be rigid")
    return chain


def _failing_spring(builder):
    """The element index of the first spring block of ``builder`` whose stiffness is not finite or
    not Cholesky-factorable (what Chain's construction needs), or None."""
    for block in getattr(builder, "_springs", ()):
        K = np.asarray(block.stiffness, dtype=float)
        try:
            if np.isfinite(K).all():
                np.linalg.cholesky(K)
                continue
        except np.linalg.LinAlgError:
            pass
        return block.element
    return None


def _check_structure(chain, length_scale, where: _Where):
    """Reject a chain whose springs and passive joints miss a twist direction at a generic
    configuration (so at every configuration); directions are reported at the initial values
    where the rank there is the generic one."""
    from .stiffness import describe_twist, span_rank

    rng = np.random.default_rng(12345)
    x = np.tile(chain.initial, (2, 1))  # [initial values, a generic configuration near them]
    x[1, chain.ik_unknowns] += rng.uniform(-0.7, 0.7, len(chain.ik_unknowns))
    try:
        rank, missing = span_rank(chain, x, length_scale)
    except (ValueError, ArithmeticError) as exc:
        if isinstance(exc, ModelError):
            raise
        raise where.error(f"cannot check the chain's structure: {_reason(exc)}") from exc
    if rank[1] >= 6:
        return
    at = 0 if rank[0] == rank[1] else 1
    dirs = missing(at)
    place = "the elements' initial values" if at == 0 else "a configuration near them"
    raise ChainRigidityError(
        f"its virtual springs and passive joints span only {int(rank[1])} of 6 twist directions "
        "at every configuration, so the chain would be rigid along: "
        + "; ".join(describe_twist(d) for d in dirs)
        + f" (twists at the tool point, world frame, at {place}). Add a virtual spring "
        "(spring, spring1) or passive joint for the missing direction(s).",
        missing=dirs, file=where.file, chain=chain.name)


def robot_from_dict(data, source=None) -> Robot:
    """Build a :class:`Robot` from the parsed contents of a ``pkmstiff/1`` file."""
    where = _Where(source)
    data = _mapping(data, where, "the robot file")
    _known_keys(data, TOP_KEYS, where, "the robot file")
    if "format" not in data:
        raise where.at(key="format").error(f"missing; a robot file starts with 'format: {FORMAT}'")
    fmt = data["format"]
    if fmt != FORMAT:
        raise where.at(key="format").error(f"expected format: {FORMAT}, got {_got(fmt)} "
                                           "(this version of pkmstiff reads only that format)")
    name = data.get("name", Path(source).stem if source else "robot")
    if not isinstance(name, str):
        raise where.at(key="name").error(f"name must be a string, got {_got(name)}")
    units = data.get("units", {"length": "mm", "force": "N"})
    units = _mapping(units, where.at(key="units"), "units")
    _known_keys(units, {"length", "force"}, where.at(key="units"), "units")
    if not all(isinstance(v, str) for v in units.values()):
        raise where.at(key="units").error("units are names like {length: mm, force: N}")
    units = {"length": units.get("length", "mm"), "force": units.get("force", "N")}
    materials = _materials(data.get("materials", {}) or {}, where)
    springs = _springs(data.get("springs", {}) or {}, materials, where)
    chains_data = data.get("chains")
    if not isinstance(chains_data, list) or not chains_data:
        raise where.at(key="chains").error("the robot file needs a non-empty list of chains")
    _check_sizes(chains_data, source)
    chains, first = [], {}
    # numpy only warns on overflow; extreme values are reported as errors, the warnings are noise
    with np.errstate(all="ignore"):
        for i, c in enumerate(chains_data):
            chain = _chain(c, springs, _Where(source, chain=f"chains[{i}]"))
            j = first.setdefault(chain.name, i)
            if j != i:
                raise _Where(source, chain=_name(chain.name), key="name").error(
                    f"chain names must be unique; chains[{j}] and chains[{i}] are both named "
                    f"{short_repr(chain.name, 60)}")
            chains.append(chain)
        robot = Robot(name=name, chains=tuple(chains), units=units, source=source)
        length_scale = robot.length_scale  # a property over all chains: once, not once per chain
        for chain in chains:
            _check_structure(chain, length_scale, _Where(source, chain=_name(chain.name)))
    return robot


def read_robot_dict(path) -> dict:
    """The parsed contents of a robot file (a dict, aliases shared), for editing before
    :func:`robot_from_dict` (identification, sweeps)."""
    data = read_yaml(path)
    if data is None:
        raise RobotFileError(f"the file is empty; a robot file starts with 'format: {FORMAT}'",
                             file=str(path))
    if not isinstance(data, dict):
        raise RobotFileError(f"a robot file is a YAML mapping starting with 'format: {FORMAT}'",
                             file=str(path))
    return data


def load(path) -> Robot:
    """Read a robot file (format ``pkmstiff/1``) and return the :class:`Robot`.

    Raises
    ------
    RobotFileError
        If the file cannot be read or does not describe a valid robot; the message names the
        file, chain, element index and key. Files larger than :data:`MAX_FILE_BYTES`, nested
        deeper than :data:`MAX_DEPTH` or whose aliases expand beyond :data:`MAX_ALIAS_EXPANSION`
        are refused with such an error too.
    """
    data = read_yaml(path)
    if data is None:
        raise RobotFileError(f"the file is empty; a robot file starts with 'format: {FORMAT}'",
                             file=str(path))
    return robot_from_dict(data, source=str(path))
