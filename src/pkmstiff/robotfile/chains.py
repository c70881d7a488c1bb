"""The ``chains`` section of a robot file: each element read into :class:`~pkmstiff.model.ChainBuilder`
calls, a chain's size estimated before it is built, and its structure checked after."""

from __future__ import annotations

import bisect
import warnings

import numpy as np

from .._util.checks import short_repr
from ..errors import ChainRigidityError, ModelError, RobotFileError, RobotFileWarning
from ..model import MAX_LINK_SEGMENTS, ChainBuilder
from .dh import dh_element
from .dh import element_size as _dh_size
from .urdf import element_size as _urdf_size
from .urdf import urdf_element
from .values import (_Where, _check_length, _axis, _got, _kind_of, _known_keys, _mapping, _name, _names, _number,
                     _reason, _unknown_name, parse_transform)

CHAIN_KEYS = {"name", "base", "elements", "tool"}
ELEMENT_KINDS = {
    # kind: (required modifiers, optional modifiers)
    "actuator": ({"stiffness"}, {"initial", "name", "limits", "preload"}),
    "fixed": (set(), set()),
    "spring": (set(), {"preload"}),
    "spring1": ({"stiffness"}, {"name", "preload"}),
    "passive": (set(), {"initial", "name", "limits"}),
    "parallelogram": (set(), {"initial", "name"}),
    "link": (set(), set()),
    "urdf": (set(), set()),
    "dh": (set(), set()),
    "mass": (set(), {"name"}),
}
#: kind: (elementary ops, variables, spring variables) that an element adds to its chain
_ELEMENT_SIZE = {"actuator": (1, 2, 1), "fixed": (0, 0, 0), "spring": (6, 6, 6),
                 "spring1": (1, 1, 1), "parallelogram": (8, 7, 6),
                 "mass": (0, 0, 0)}
PARALLELOGRAM_KEYS = {"axis", "length", "width", "bar", "free_stiffness"}
LINK_KEYS = {"spring", "segments"}
MASS_KEYS = {"m", "com", "name"}
#: a beam spring's tip is where its beam's length puts it when the translation before the spring
#: matches that length to this relative tolerance (file values carry about 6 significant digits)
BEAM_PLACEMENT_RTOL = 1e-6


def _element_key(data):
    if isinstance(data, dict):
        kinds = [k for k in data if k in ELEMENT_KINDS]
        if len(kinds) == 1:
            return kinds[0]
    return None


def _element(builder: ChainBuilder, data, springs, where: _Where, links=None, continued=()):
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
        if axis[0] == "t":
            _check_length(q0, where.at(key="initial"), "initial")
        limits = _limits(data, [axis], where)
        builder.actuator(axis, k, initial=q0, name=name,
                         limits=None if limits is None else limits[0],
                         preload=_preload(data, 1, where))
    elif kind == "spring1":
        axis = _axis(value, wk)
        builder.spring1(axis, _number(data["stiffness"], where.at(key="stiffness"), positive=True),
                        name=name, preload=_preload(data, 1, where))
    elif kind == "spring":
        if not isinstance(value, str) or value not in springs:
            raise wk.error(_unknown_name(value, springs, "spring"))
        _check_beam_placement(builder, value, (links or {}).get(value), wk)
        builder.spring(value, springs[value], preload=_preload(data, 6, where))
    elif kind == "link":
        _link(builder, value, springs, links or {}, wk)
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
        for v, a in zip(q0, axes):
            if a[0] == "t":
                _check_length(v, where.at(key="initial"), "initial")
        builder.passive(axes, initial=q0, name=name, limits=_limits(data, axes, where))
    elif kind == "parallelogram":
        _parallelogram(builder, value, data, springs, name, where, wk)
    elif kind == "mass":
        m, com, label = point_mass(value, wk, "mass")
        if label is not None and name is not None:
            raise where.at(key="name").error("give the mass's name once: as name: next to mass:, "
                                             "or inside the mass mapping, not both")
        builder.mass(m, com, name=name if name is not None else label)
    elif kind == "urdf":
        urdf_element(builder, value, wk, continued=continued)
    elif kind == "dh":
        dh_element(builder, value, wk)


def point_mass(value, where: _Where, what: str) -> tuple:
    """``{m: MASS, com: [x, y, z], name: NAME}`` (``com`` default ``[0, 0, 0]``, lengths in the
    file's length unit; ``name`` optional) as ``(m, com (3,), name or None)``; ``where`` is the
    place of the mapping (key ``mass`` or ``payload``), every error names the key."""
    value = _mapping(value, where, what)
    _known_keys(value, MASS_KEYS, where, what)
    if "m" not in value:
        raise where.at(key=f"{where.key}.m").error(
            f"{what} needs m: the mass (> 0, the robot's mass unit, kg by default), e.g. "
            "{m: 12.5, com: [0, 0, 100]}")
    wm = where.at(key=f"{where.key}.m")
    m = _number(value["m"], wm)
    if not m > 0:
        raise wm.error(f"a mass must be positive (the robot's mass unit, kg by default), got "
                       f"{m!r}; leave out a body that carries nothing")
    com = value.get("com", [0.0, 0.0, 0.0])
    wc = where.at(key=f"{where.key}.com")
    if not isinstance(com, list) or len(com) != 3:
        raise wc.error(f"com must be the centre of mass [x, y, z] (three lengths, in the frame "
                       f"where the {what} sits), got {_kind_of(com)}")
    com = np.array([_check_length(_number(v, wc.at(key=f"{wc.key}[{i}]")),
                                  wc.at(key=f"{wc.key}[{i}]"), "com") for i, v in enumerate(com)])
    name = value.get("name")
    if name is not None and not isinstance(name, str):
        raise where.at(key=f"{where.key}.name").error(f"name must be a string, got {_got(name)}")
    return m, com, name


def _preload(data, k, where: _Where):
    """The ``preload`` key of an actuator or spring1 (a force or moment: one number) or of a
    spring (six: Fx Fy Fz Mx My Mz in its local frame), in the file's force (and force times
    length) unit; None where absent."""
    if "preload" not in data:
        return None
    value, w = data["preload"], where.at(key="preload")
    if k == 1:
        return _number(value, w)
    if not isinstance(value, list) or len(value) != 6:
        raise w.error(f"a spring's preload is the wrench it carries at assembly, six numbers "
                      f"[Fx, Fy, Fz, Mx, My, Mz] in its local frame, got {_kind_of(value)}")
    return [_number(v, w.at(key=f"preload[{i}]")) for i, v in enumerate(value)]


def _limits(data, axes, where: _Where):
    """The ``limits`` key of a joint element with joint ``axes`` as one (lower, upper) pair per
    axis (length unit, or rad for ``rx ry rz``: angle strings such as ``'-90deg'`` allowed;
    ``null`` for no bound on that side), or None where the key is absent.

    ``[lo, hi]`` is the pair of a single axis; ``[[lo, hi], ...]`` one pair per axis, in the
    order of ``axes`` (a single axis may be written either way)."""
    if "limits" not in data:
        return None
    value, w = data["limits"], where.at(key="limits")
    pairs = value if isinstance(value, list) and value and all(
        isinstance(v, list) for v in value) else [value]
    if len(pairs) != len(axes):
        what = "[lower, upper]" if len(axes) == 1 else f"one [lower, upper] pair per axis " \
            f"({len(axes)}: {', '.join(axes)})"
        raise w.error(f"limits needs {what}, got {_got(value)}")
    out = []
    for i, (pair, axis) in enumerate(zip(pairs, axes)):
        wi = w if len(axes) == 1 else w.at(key=f"limits[{i}]")
        if not isinstance(pair, list) or len(pair) != 2:
            raise wi.error(f"limits of axis {axis} must be a pair [lower, upper], got "
                           f"{_got(pair)}")
        lo, hi = (bound if pair[j] is None else
                  _number(pair[j], wi, angle=axis[0] == "r")
                  for j, bound in enumerate((-np.inf, np.inf)))
        if not lo <= hi:
            raise wi.error(f"limits of axis {axis}: the lower bound {_bound(lo, axis)} is above "
                           f"the upper bound {_bound(hi, axis)}")
        out.append((lo, hi))
    return out


def _bound(value, axis) -> str:
    """A limit as a message shows it: a length, or an angle in rad and degrees."""
    return f"{value:g}" if axis[0] == "t" else f"{value:g} rad ({np.rad2deg(value):g} deg)"


def _link(builder, value, springs, links, wk):
    """``link: NAME`` or ``link: {spring: NAME, segments: N | auto}``."""
    segments = 1
    if isinstance(value, dict):
        _known_keys(value, LINK_KEYS, wk, "link")
        if "spring" not in value:
            raise wk.error("a link needs spring: NAME (a beam or multibeam spring), e.g. "
                           "{spring: leg, segments: 8}")
        segments = value.get("segments", 1)
        if not (segments == "auto" or (isinstance(segments, int) and not isinstance(segments, bool)
                                       and 1 <= segments <= MAX_LINK_SEGMENTS)):
            raise wk.at(key="link.segments").error(
                f"segments must be an integer from 1 to {MAX_LINK_SEGMENTS} or auto, got "
                f"{_got(segments)}")
        value = value["spring"]
        wk = wk.at(key="link.spring")
    if not isinstance(value, str) or value not in springs:
        raise wk.error(_unknown_name(value, springs, "spring"))
    link = links.get(value)
    if isinstance(link, str):
        raise wk.error(f"spring {short_repr(value, 60)} cannot be a link: {link}")
    builder.link(value, link, segments=segments)


def _check_beam_placement(builder, name, link, wk):
    """Warn when a beam spring is not at the tip of the translation before it: its stiffness is
    that of a cantilever clamped a beam length behind the spring, along local -x."""
    if link is None or isinstance(link, str):
        return
    T = builder.pending_transform  # the constant transform since the last joint or spring
    root = -T[:3, :3].T @ T[:3, 3]  # the previous frame's origin, in the spring's frame
    L = link.length
    if np.linalg.norm(root + np.array([L, 0.0, 0.0])) <= BEAM_PLACEMENT_RTOL * L:
        return
    warnings.warn(RobotFileWarning(
        f"spring {short_repr(name, 60)} is a beam of length {L:.6g} along local x, so its "
        f"stiffness is that of a cantilever whose root is {L:.6g} behind it along -x; but the "
        "frame before it (the last joint or spring, through the fixed transforms since) is at "
        f"({root[0]:.6g}, {root[1]:.6g}, {root[2]:.6g}) in the spring's frame. Place a beam "
        f"spring at the tip of its beam (fixed: {{tx: {L:.6g}}} right before it) or write the "
        f"pair as link: {short_repr(name, 60)}; elsewhere its unloaded stiffness is not the "
        "beam's", file=wk.file, chain=wk.chain, element=wk.element, key=wk.key), stacklevel=2)


def _parallelogram(builder, value, data, springs, name, where, wk):
    from ..links.parallelogram import PARALLELOGRAM_AXES, parallelogram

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
    length = _check_length(_number(value["length"], wk.at(key="parallelogram.length"),
                                   positive=True), wk.at(key="parallelogram.length"), "length")
    width = _check_length(_number(value["width"], wk.at(key="parallelogram.width"), positive=True),
                          wk.at(key="parallelogram.width"), "width")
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
            elif kind == "link":  # a 6-dof spring per segment ("auto" builds one)
                n = e[kind].get("segments", 1) if isinstance(e[kind], dict) else 1
                k = 6 * (n if isinstance(n, int) and 1 <= n <= MAX_LINK_SEGMENTS else 1)
                ops, n_vars, n_theta = ops + k, n_vars + k, n_theta + k
            elif kind in ("urdf", "dh"):  # estimated from the raw data (the joints named)
                o, v, t = (_urdf_size if kind == "urdf" else _dh_size)(e[kind])
                ops, n_vars, n_theta = ops + o, n_vars + v, n_theta + t
            elif kind in _ELEMENT_SIZE:
                o, v, t = _ELEMENT_SIZE[kind]
                ops, n_vars, n_theta = ops + o, n_vars + v, n_theta + t
    return ops, n_vars, n_theta


def _model_bytes(ops: int, n_vars: int, n_theta: int) -> int:
    """Memory of a chain's dense model arrays (Chain: constants, incidence, spring K and C), plus
    about 500 bytes of Python objects per variable."""
    return 8 * (16 * (ops + 1) + ops * n_vars + 2 * n_theta**2) + 500 * n_vars




def _chain(data, springs, where: _Where, links=None):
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
    starts = []  # the builder's first element of each file element (urdf and dh add several)
    for i, element in enumerate(elements):
        wi = w.at(element=i)
        starts.append(len(builder.elements))
        try:
            _element(builder, element, springs, wi, links, _later_urdf(elements, i))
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
        if element is not None:
            element = bisect.bisect_right(starts, element) - 1
        wf = w if element is None else w.at(element=element, key=_element_key(elements[element]))
        raise wf.error(f"cannot build the chain's model: {_reason(exc)}") from exc
    if chain.n_vars == 0:
        raise w.error("chain has no joints or springs: it would be rigid")
    return chain


def _later_urdf(elements, i) -> list:
    """The ``urdf`` mappings of the elements after element ``i`` (raw data): a ``urdf`` element
    leaves the links that a later one of the same file carries to that one (no mass twice)."""
    e = elements[i]
    if not (isinstance(e, dict) and isinstance(e.get("urdf"), dict)):
        return []
    return [x["urdf"] for x in elements[i + 1:]
            if isinstance(x, dict) and isinstance(x.get("urdf"), dict)]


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
    from ..stiffness import describe_twist, span_rank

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


