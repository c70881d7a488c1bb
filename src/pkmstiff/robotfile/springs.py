"""The ``materials`` and ``springs`` sections of a robot file: materials, beam sections, ``beam``,
``multibeam``, matrix and ``file`` springs, each read into a 6x6 stiffness with its checks."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from ..links import sections as sec
from ..links.beams import BEAM_MODELS, shear_modulus
from ..links.multibeam import BeamSegment, multibeam_compliance
from ..links.straight import BeamPiece, StraightLink
from .._util.checks import short_repr
from .._util.yamlio import MAX_DEPTH, OutOfRange, literal, read_text
from .values import (_Where, _got, _kind_of, _known_keys, _label, _mapping, _matrix, _name, _names,
                     _number, _reason, _spd, _unknown_name, _usable_stiffness, parse_transform)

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
    piece = _beam_piece(data, materials, where)
    try:
        C = piece.compliance(piece.length)
    except (ValueError, ArithmeticError) as exc:
        raise where.error(_reason(exc)) from None
    if not np.isfinite(C).all():
        section = piece.section
        raise where.error(f"the beam's compliance is not finite (L = {piece.length:.6g}, E = "
                          f"{piece.E:.6g}, G = {piece.G:.6g}, A = {section.A:.6g}, Iy = "
                          f"{section.Iy:.6g}, Iz = {section.Iz:.6g}, J = {section.J:.6g} overflow "
                          "or underflow the float range): check these for extreme magnitudes")
    return C


def _beam_piece(data, materials, where: _Where) -> BeamPiece:
    """The parameters of a ``beam`` spring, checked."""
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
    return BeamPiece(length, E, G, section, model, rotation)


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


def _springs(data, materials, where: _Where) -> tuple:
    """({name: 6x6 stiffness}, {name: StraightLink, or why the spring cannot be a link (str)})."""
    # numpy only warns on overflow; every result is checked, so its warnings would only be noise
    stiffness, links = {}, {}
    with np.errstate(all="ignore"):
        for name, s in _mapping(data, where, "springs").items():
            w = where.at(key=f"springs.{_name(name)}")
            stiffness[name] = _spring(name, s, materials, w)
            links[name] = _straight_link(s, materials, w)
    return stiffness, links


def _straight_link(s: dict, materials, where: _Where):
    """The :class:`StraightLink` of a (checked) ``beam`` or collinear ``multibeam`` spring for the
    ``link`` element, or a sentence saying why the spring cannot be one."""
    scale = float(s.get("scale", 1.0))
    if "beam" in s:
        return StraightLink([_beam_piece(s["beam"], materials, where.at(key=f"{where.key}.beam"))],
                            scale=scale)
    if "multibeam" in s:
        pieces = []
        for i, item in enumerate(s["multibeam"]):
            (kind, value), = item.items()
            wi = where.at(key=f"{where.key}.multibeam[{i}].{kind}")
            if kind == "fixed":
                if not np.array_equal(parse_transform(value, wi), np.eye(4)):
                    return (f"its multibeam item {i} is a fixed transform, so its beams are not "
                            "collinear; a link is a straight row of beams along local x (write "
                            "the fixed transforms and the spring by hand for a bent link)")
                continue
            pieces.append(_beam_piece(value, materials, wi))
        return StraightLink(pieces, scale=scale)
    kind = next(k for k in s if k in SPRING_KINDS)
    return (f"it is given by {kind!r}, which has no length or section to divide into segments; a "
            "link needs a beam or a multibeam of collinear beams (write fixed: {tx: L} and "
            "spring: NAME for a spring given as a matrix)")


