"""Reader and validator of robot description files, format ``pkmstiff/1`` (YAML).

The format is documented in ``docs/robot-file.md``. Files are read with ``yaml.safe_load``: nothing in a
file is executed. Every problem is reported as a :class:`RobotFileError` naming the file, the chain,
the element index (0-based, as in the ``elements:`` list) and the key.
"""

from __future__ import annotations

import difflib
import re
from pathlib import Path

import numpy as np
import yaml

from .errors import ChainRigidityError, RobotFileError
from .links import sections as sec
from .links.beams import BEAM_MODELS, beam_compliance, shear_modulus
from .links.multibeam import BeamSegment, multibeam_compliance
from .model import ChainBuilder, Robot
from .transforms import AXES, elementary

__all__ = ["load", "robot_from_dict", "read_robot_dict", "read_yaml", "parse_transform", "FORMAT"]

FORMAT = "pkmstiff/1"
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
_NUMBER = r"[-+]?(?:\d+\.?\d*|\.\d+)(?:[eE][-+]?\d+)?"
_ANGLE = re.compile(rf"^\s*({_NUMBER})\s*(deg|rad)\s*$")
# PyYAML follows YAML 1.1, where 7e4 and 2.1e5 (no dot, or no exponent sign) are strings, not numbers
_FLOAT = re.compile(rf"^\s*{_NUMBER}\s*$")


class _Loader(yaml.SafeLoader):
    """The safe loader (no tags that build Python objects) that also rejects repeated keys, which
    plain YAML silently resolves by keeping the last one."""


def _construct_mapping(loader, node, deep=False):
    seen = {}
    for key_node, _ in node.value:
        if key_node.tag == "tag:yaml.org,2002:merge":
            continue  # keys merged in with <<: *anchor may be overridden; only explicit keys count
        key = loader.construct_object(key_node, deep=deep)
        try:
            first = seen.setdefault(key, key_node)
        except TypeError:
            continue  # unhashable key: construct_mapping reports it
        if first is not key_node:
            raise yaml.constructor.ConstructorError(
                None, None, f"key {key!r} appears twice (first at line {first.start_mark.line + 1})",
                key_node.start_mark)
    return yaml.SafeLoader.construct_mapping(loader, node, deep=deep)


_Loader.add_constructor(yaml.resolver.BaseResolver.DEFAULT_MAPPING_TAG, _construct_mapping)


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
def _number(value, where: _Where, *, positive=False, angle=False) -> float:
    if isinstance(value, str) and _FLOAT.match(value):
        value = float(value)  # e.g. 7e4, which YAML 1.1 reads as a string
    if isinstance(value, str) and angle:
        m = _ANGLE.match(value)
        if not m:
            raise where.error(f"cannot read angle {value!r}; write a number in rad or e.g. '90deg'")
        v = float(m.group(1))
        value = np.deg2rad(v) if m.group(2) == "deg" else v
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        kind = "an angle (number in rad or e.g. '90deg')" if angle else "a number"
        raise where.error(f"expected {kind}, got {value!r}")
    value = float(value)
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
            got = type(value).__name__
        elif not all(isinstance(r, list) for r in rows):
            got = f"a list of {len(rows)} items that are not all rows (lists of numbers)"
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
    asym = np.abs(M - M.T) / scale
    if asym.max() > 1e-9:
        i, j = np.unravel_index(np.argmax(asym), asym.shape)
        raise where.error(f"{what} must be symmetric; element [{i}][{j}] = {M[i, j]:.6g} but "
                          f"[{j}][{i}] = {M[j, i]:.6g}")
    M = 0.5 * (M + M.T)
    if np.any(np.diag(M) <= 0):
        raise where.error(f"{what} must be positive definite; its diagonal has non-positive "
                          f"entries {np.diag(M).tolist()}")
    Ms = M / np.outer(d, d)
    eig = np.linalg.eigvalsh(Ms)
    if eig[0] <= 1e-12 * eig[-1]:
        raise where.error(f"{what} must be positive definite; its smallest eigenvalue (after "
                          f"scaling by the diagonal) is {eig[0]:.3g}")
    return M


def _mapping(value, where: _Where, what: str) -> dict:
    if not isinstance(value, dict):
        raise where.error(f"{what} must be a mapping (key: value), got {type(value).__name__}")
    return value


def _known_keys(data: dict, allowed, where: _Where, what: str):
    unknown = [str(k) for k in data if k not in allowed]
    if unknown:
        key = f"{where.key}.{unknown[0]}" if where.key else unknown[0]
        names = []
        for k in unknown:
            close = difflib.get_close_matches(k, sorted(allowed), n=1)
            names.append(f"{k!r} (did you mean {close[0]!r}?)" if close else repr(k))
        s = "s" if len(unknown) > 1 else ""
        raise where.at(key=key).error(
            f"unknown key{s} {', '.join(names)} in {what}; allowed keys: {', '.join(sorted(allowed))}")


# -- transforms -----------------------------------------------------------------------------------
def parse_transform(value, where: _Where | None = None) -> np.ndarray:
    """A TRANSFORM: ``{tx: 1.0}``, a list of such one-key mappings (left to right), ``{matrix: 4x4}``,
    ``[]`` or null (identity). Returns a 4x4 rigid transform."""
    where = where or _Where(None)
    if value is None:
        return np.eye(4)
    if isinstance(value, list):
        T = np.eye(4)
        for i, op in enumerate(value):
            T = T @ parse_transform(op, where.at(key=f"{where.key}[{i}]" if where.key else f"[{i}]"))
        return T
    if not isinstance(value, dict) or len(value) != 1:
        raise where.error("a transform is one mapping like {tx: 10.0} or {rz: '90deg'} or "
                          "{matrix: [[..4 rows..]]}, or a list of them applied left to right; got "
                          f"{value!r}")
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
        raise where.error(f"unknown transform {op!r}; expected one of {', '.join(AXES)} or matrix")
    a = AXES.index(op)
    return elementary(a, _number(arg, where, angle=a >= 3))


# -- materials, springs ---------------------------------------------------------------------------
def _materials(data, where: _Where) -> dict:
    out = {}
    for name, m in _mapping(data, where, "materials").items():
        w = where.at(key=f"materials.{name}")
        m = _mapping(m, w, f"material {name!r}")
        _known_keys(m, {"E", "G", "nu"}, w, f"material {name!r}")
        if "E" not in m:
            raise w.error("material needs Young's modulus E and one of G or nu")
        E = _number(m["E"], w.at(key=f"materials.{name}.E"), positive=True)
        if ("G" in m) == ("nu" in m):
            raise w.error("give exactly one of G (shear modulus) or nu (Poisson's ratio)")
        if "G" in m:
            G = _number(m["G"], w.at(key=f"materials.{name}.G"), positive=True)
        else:
            nu = _number(m["nu"], w.at(key=f"materials.{name}.nu"))
            if not -1.0 < nu < 0.5:
                raise w.at(key=f"materials.{name}.nu").error(
                    f"Poisson's ratio must lie in (-1, 0.5), got {nu}")
            G = shear_modulus(E, nu)
        out[name] = (E, G)
    return out


def _section(data, where: _Where) -> sec.Section:
    if not isinstance(data, dict) or len(data) != 1:
        raise where.error(f"section must be one of {', '.join(SECTIONS)}, e.g. "
                          "{circle: {diameter: 20}}")
    (kind, params), = data.items()
    w = where.at(key=f"{where.key}.{kind}")
    if kind not in SECTIONS:
        raise w.error(f"unknown section {kind!r}; expected one of {', '.join(SECTIONS)}")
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
    except ValueError as exc:
        raise w.error(str(exc)) from None


def _beam(data, materials, where: _Where) -> np.ndarray:
    """Tip compliance (6x6) of a ``beam`` spring."""
    data = _mapping(data, where, "beam")
    _known_keys(data, BEAM_KEYS, where, "beam")
    for k in ("length", "material", "section"):
        if k not in data:
            raise where.error(f"beam needs length, material and section; missing {k}")
    length = _number(data["length"], where.at(key=f"{where.key}.length"), positive=True)
    mat = data["material"]
    if mat not in materials:
        raise where.at(key=f"{where.key}.material").error(
            f"unknown material {mat!r}; defined materials: {', '.join(materials) or '(none)'}")
    E, G = materials[mat]
    section = _section(data["section"], where.at(key=f"{where.key}.section"))
    model = data.get("model", "euler-bernoulli")
    if model not in BEAM_MODELS:
        raise where.at(key=f"{where.key}.model").error(
            f"unknown beam model {model!r}; expected one of {', '.join(BEAM_MODELS)}")
    rotation = _number(data.get("rotation", 0.0), where.at(key=f"{where.key}.rotation"), angle=True)
    try:
        return beam_compliance(length, E, G, section, model=model, rotation=rotation)
    except ValueError as exc:
        raise where.error(str(exc)) from None


def _multibeam(data, materials, where: _Where) -> np.ndarray:
    """Compliance (6x6, link end frame) of a ``multibeam`` spring: a list of ``{beam: ...}`` and
    ``{fixed: TRANSFORM}`` items from the link's root to its end (paper section 4.2)."""
    if not isinstance(data, list) or not data:
        raise where.error("multibeam is a non-empty list of {beam: {...}} and {fixed: TRANSFORM} "
                          "items, from the link's root to its end")
    segments, before = [], np.eye(4)
    for i, item in enumerate(data):
        wi = where.at(key=f"{where.key}[{i}]")
        if not isinstance(item, dict) or len(item) != 1 or next(iter(item)) not in ("beam", "fixed"):
            raise wi.error("each multibeam item is {beam: {...}} or {fixed: TRANSFORM}")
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
    return multibeam_compliance(segments, after=before)[0]


SPRING_KINDS = ("stiffness", "compliance", "beam", "multibeam", "file")


def _spring_file(value, where: _Where) -> np.ndarray:
    """A 6x6 stiffness from a JSON file (e.g. written by ``pkmstiff link-fea --output``): its
    ``stiffness`` key, or the inverse of its ``compliance``. Relative paths are relative to the
    robot file's folder."""
    import json

    if not isinstance(value, str):
        raise where.error(f"file must be a path (string), got {value!r}")
    base = Path(where.file).parent if where.file else Path.cwd()
    path = (base / value) if not Path(value).is_absolute() else Path(value)
    try:
        doc = json.loads(path.read_text(encoding="utf-8"))
    except OSError as exc:
        raise where.error(f"cannot read spring file {str(path)!r}: {exc.strerror or exc}") from None
    except ValueError as exc:
        raise where.error(f"spring file {str(path)!r} is not valid JSON: {exc}") from None
    if not isinstance(doc, dict) or not ({"stiffness", "compliance"} & set(doc)):
        raise where.error(f"spring file {str(path)!r} needs a 'stiffness' or 'compliance' 6x6 matrix")
    kind = "stiffness" if "stiffness" in doc else "compliance"
    M = _spd(_matrix(doc[kind], (6, 6), where), where, f"{kind} matrix of {str(path)!r}")
    return M if kind == "stiffness" else np.linalg.inv(M)


def _spring(name, s, materials, where: _Where) -> np.ndarray:
    s = _mapping(s, where, f"spring {name!r}")
    _known_keys(s, set(SPRING_KINDS) | {"scale"}, where, f"spring {name!r}")
    kinds = [k for k in s if k in SPRING_KINDS]
    if len(kinds) != 1:
        raise where.error(f"a spring is given by exactly one of {', '.join(SPRING_KINDS)}; "
                          f"found {', '.join(kinds) or 'none'}")
    kind, value = kinds[0], s[kinds[0]]
    wk = where.at(key=f"{where.key}.{kind}")
    if kind == "beam":
        K = np.linalg.inv(_beam(value, materials, wk))
    elif kind == "multibeam":
        K = np.linalg.inv(_multibeam(value, materials, wk))
    elif kind == "file":
        K = _spring_file(value, wk)
    else:
        M = _spd(_matrix(value, (6, 6), wk), wk, f"{kind} matrix")
        K = M if kind == "stiffness" else np.linalg.inv(M)
    if "scale" in s:
        K = K * _number(s["scale"], where.at(key=f"{where.key}.scale"), positive=True)
    return 0.5 * (K + K.T)


def _springs(data, materials, where: _Where) -> dict:
    return {name: _spring(name, s, materials, where.at(key=f"springs.{name}"))
            for name, s in _mapping(data, where, "springs").items()}


# -- chains ---------------------------------------------------------------------------------------
def _axis(value, where: _Where) -> str:
    if value not in AXES:
        raise where.error(f"unknown axis {value!r}; expected one of {', '.join(AXES)}")
    return value


def _element(builder: ChainBuilder, data, springs, where: _Where):
    if not isinstance(data, dict):
        raise where.error(f"an element must be a mapping with one of the keys "
                          f"{', '.join(ELEMENT_KINDS)}, got {data!r}")
    kinds = [k for k in data if k in ELEMENT_KINDS]
    if len(kinds) != 1:
        unknown = [k for k in data if k not in ELEMENT_KINDS]
        hint = f" (unknown keys: {', '.join(map(str, unknown))})" if unknown else ""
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
        raise where.at(key="name").error(f"name must be a string, got {name!r}")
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
            raise wk.error(f"unknown spring {value!r}; defined springs: "
                           f"{', '.join(springs) or '(none)'}")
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
    from .links.parallelogram import PARALLELOGRAM_AXES

    value = _mapping(value, wk, "parallelogram")
    _known_keys(value, PARALLELOGRAM_KEYS, wk, "parallelogram")
    for k in ("axis", "length", "width", "bar"):
        if k not in value:
            raise wk.error(f"parallelogram needs axis, length, width and bar; missing {k}")
    axis = value["axis"]
    if axis not in PARALLELOGRAM_AXES:
        raise wk.at(key="parallelogram.axis").error(
            f"parallelogram axis must be one of {', '.join(PARALLELOGRAM_AXES)}, got {axis!r}")
    bar = value["bar"]
    if not isinstance(bar, str) or bar not in springs:
        raise wk.at(key="parallelogram.bar").error(
            f"unknown spring {bar!r}; defined springs: {', '.join(springs) or '(none)'}")
    length = _number(value["length"], wk.at(key="parallelogram.length"), positive=True)
    width = _number(value["width"], wk.at(key="parallelogram.width"), positive=True)
    free = value.get("free_stiffness")
    if free is not None:
        free = _number(free, wk.at(key="parallelogram.free_stiffness"), positive=True)
    q0 = _number(data.get("initial", 0.0), where.at(key="initial"), angle=True)
    builder.parallelogram(axis, length, width, springs[bar], initial=q0, free_stiffness=free,
                          name=name or "parallelogram")


def _chain(data, springs, where: _Where):
    data = _mapping(data, where, "a chain")
    name = data.get("name")
    if not isinstance(name, str) or not name:
        got = "it has none" if name is None else f"got {name!r}"
        raise where.at(key="name").error(f"every chain needs a name (a non-empty string); {got}")
    w = where.at(chain=name)
    _known_keys(data, CHAIN_KEYS, w, "a chain")
    elements = data.get("elements")
    if not isinstance(elements, list) or not elements:
        raise w.at(key="elements").error("a chain needs a non-empty list of elements")
    builder = ChainBuilder(name, parse_transform(data.get("base"), w.at(key="base")))
    for i, element in enumerate(elements):
        _element(builder, element, springs, w.at(element=i))
    chain = builder.build(tool=parse_transform(data.get("tool"), w.at(key="tool")))
    if chain.n_vars == 0:
        raise w.error("chain has no joints or springs: it would be rigid")
    return chain


def _check_structure(chain, length_scale, where: _Where):
    """Reject a chain whose springs and passive joints miss a twist direction at a generic
    configuration (so at every configuration); directions are reported at the initial values
    where the rank there is the generic one."""
    from .stiffness import describe_twist, span_rank

    rng = np.random.default_rng(12345)
    x = np.tile(chain.initial, (2, 1))  # [initial values, a generic configuration near them]
    x[1, chain.ik_unknowns] += rng.uniform(-0.7, 0.7, len(chain.ik_unknowns))
    rank, missing = span_rank(chain, x, length_scale)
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
        raise where.at(key="format").error(f"expected format: {FORMAT}, got {fmt!r} "
                                           "(this version of pkmstiff reads only that format)")
    name = data.get("name", Path(source).stem if source else "robot")
    if not isinstance(name, str):
        raise where.at(key="name").error(f"name must be a string, got {name!r}")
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
    chains = tuple(_chain(c, springs, _Where(source, chain=f"chains[{i}]"))
                   for i, c in enumerate(chains_data))
    names = [c.name for c in chains]
    for i, n in enumerate(names):
        if names.index(n) != i:
            raise _Where(source, chain=n, key="name").error(
                f"chain names must be unique; chains[{names.index(n)}] and chains[{i}] are both "
                f"named {n!r}")
    robot = Robot(name=name, chains=chains, units=units, source=source)
    for chain in chains:
        _check_structure(chain, robot.length_scale, _Where(source, chain=chain.name))
    return robot


def read_yaml(path, what: str = "robot file", error=RobotFileError):
    """The parsed YAML of a file, with the robot-file reader's safe loader (nothing in the file is
    executed, repeated keys are errors); YAML aliases stay shared objects. ``error`` is the
    exception type raised (with the file named) when the file cannot be read or parsed."""
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except OSError as exc:
        raise error(f"cannot read {what}: {exc.strerror or exc}", file=str(path)) from None
    except UnicodeDecodeError as exc:
        raise error(f"cannot read {what}: not UTF-8 text (byte {exc.start}); a {what} is a YAML "
                    "text file", file=str(path)) from None
    try:
        return yaml.load(text, Loader=_Loader)
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        at = f" at line {mark.line + 1}, column {mark.column + 1}" if mark else ""
        problem = getattr(exc, "problem", None) or str(exc)
        raise error(f"invalid YAML{at}: {problem}", file=str(path)) from None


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
        file, chain, element index and key.
    """
    data = read_yaml(path)
    if data is None:
        raise RobotFileError(f"the file is empty; a robot file starts with 'format: {FORMAT}'",
                             file=str(path))
    return robot_from_dict(data, source=str(path))
