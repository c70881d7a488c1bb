"""A self-contained HTML stiffness report of one robot, or a side-by-side comparison of two.

:func:`build_report` (and :func:`write_report`, used by ``pkmstiff report``) produces one HTML page
that needs no network to be viewed: CSS inline, figures embedded as base64 PNG images, no scripts,
no external fonts. It contains

1. the model summary of each robot: chains, elements, virtual springs (stiffness in the file's units),
   units and source file;
2. the compliance tables at characteristic points in the layout of the paper's Tables 1-2:
   ``k_tran x 1e4`` (length/force) and ``k_rot x 1e7`` (rad/(force length)), the translational and
   rotational 3x3 blocks of the compliance C = K^-1, unloaded and loaded (prescribed platform
   displacement, default (0.5, 0.5, 0.5, 0, 0, 0)), with the loaded-vs-unloaded change;
3. the wrenches of the loaded mode (the paper's Table 3): F and M at every point;
4. for two robots, their ratios at every point (the paper's "parallelograms raise the rotational
   stiffness about tenfold");
5. figures: the compliance diagonals at the points, workspace colour maps on a plane through the
   first point and compliance ellipsoids (from :mod:`pkmstiff.maps` and :mod:`pkmstiff.plots`),
   and, for two robots, comparison figures.

Characteristic points (:func:`characteristic_points`): by default the Orthoglide's Q0 = (0, 0, 0),
Q1 = (-73.65, -73.65, -73.65) and Q2 = (126.35, 126.35, 126.35) (length unit of the file) when every
robot reaches them at a non-singular posture; otherwise points found in the workspace: Q0 at the
origin or the robot's home point (forward kinematics of the elements' ``initial`` values), Q1 and
Q2 half-way to the workspace border along the diagonal -(1, 1, 1) and +(1, 1, 1) from Q0.

Every number comes from the library (:meth:`Robot.stiffness`, :meth:`Robot.loaded`); the HTML cells
carry the unrounded value in a ``data-value`` attribute (and a tooltip).
"""

from __future__ import annotations

import base64
import datetime
import html
import io
import math
import os
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .errors import PkmstiffError

__all__ = [
    "ORTHOGLIDE_POINTS",
    "DEFAULT_DISPLACEMENT",
    "PointAnalysis",
    "RobotAnalysis",
    "characteristic_points",
    "analyze_points",
    "build_report",
    "write_report",
    "format_number",
    "map_extent",
]

#: the paper's characteristic points of the Orthoglide (section 5, Tables 1-3), length unit mm
ORTHOGLIDE_POINTS = (("Q0", (0.0, 0.0, 0.0)),
                     ("Q1", (-73.65, -73.65, -73.65)),
                     ("Q2", (126.35, 126.35, 126.35)))
#: the paper's loaded mode (Table 3): 0.5 mm translation along x, y and z, no rotation
DEFAULT_DISPLACEMENT = (0.5, 0.5, 0.5, 0.0, 0.0, 0.0)
#: display scalings of the paper: k_tran x 1e4, k_rot x 1e7
TRAN_SCALE = 1e4
ROT_SCALE = 1e7
#: entries below this fraction of their 3x3 block's largest entry print as 0 (round-off)
ROUNDOFF = 1e-10


# ---------------------------------------------------------------------------------------------
# numbers
# ---------------------------------------------------------------------------------------------
def _decimals(v: float, digits: int) -> int | None:
    """Decimal places :func:`format_number` uses for ``v`` (None: exponent notation)."""
    if v == 0 or not math.isfinite(v):
        return 0
    e = math.floor(math.log10(abs(v)))
    if e >= 6 or e < -4:
        return None
    return max(digits - 1 - e, 0)


def format_number(v: float, digits: int = 3) -> str:
    """``v`` with ``digits`` significant digits in fixed notation (never fewer integer digits:
    1807.26 -> '1807'), exponent notation below 1e-4 or from 1e6 on; ASCII minus, so that
    ``float(text)`` reads it back."""
    v = float(v)
    if not math.isfinite(v):
        return "-" if math.isnan(v) else ("inf" if v > 0 else "-inf")
    if v == 0:
        return "0"
    d = _decimals(v, digits)
    text = f"{v:.{digits - 1}e}" if d is None else f"{v:.{d}f}"
    if float(text) == 0:  # e.g. -0.0004 rounded: print a plain 0
        return "0"
    return text


def _clean_block(B: np.ndarray) -> np.ndarray:
    """A 3x3 block with round-off entries (below ROUNDOFF of its largest entry) set to 0."""
    B = np.array(B, dtype=float)
    m = np.abs(B).max()
    B[np.abs(B) < ROUNDOFF * m] = 0.0
    return B


# ---------------------------------------------------------------------------------------------
# analysis
# ---------------------------------------------------------------------------------------------
@dataclass
class PointAnalysis:
    """The report's results at one characteristic point for one robot.

    ``compliance`` (6, 6) or None (unreachable or singular); ``loaded_*`` None when the loaded mode
    was not computed or failed (``loaded_error`` then says why)."""

    label: str
    position: np.ndarray
    reachable: bool = False
    rank: int | None = None
    stiffness: np.ndarray | None = None
    compliance: np.ndarray | None = None
    error: str | None = None
    loaded_wrench: np.ndarray | None = None
    loaded_compliance: np.ndarray | None = None
    loaded_stable: bool | None = None
    loaded_iterations: int | None = None
    loaded_error: str | None = None

    @property
    def ok(self) -> bool:
        return self.compliance is not None


@dataclass
class RobotAnalysis:
    robot: object
    points: list
    displacement: np.ndarray | None
    maps: dict = field(default_factory=dict)


def _load_robot(robot):
    from .robotfile import load

    if isinstance(robot, (str, os.PathLike)):
        return load(robot)
    return robot


def _point_ok(robot, position) -> bool:
    """True if ``robot`` reaches ``position`` (rotation 0) at a non-singular posture."""
    try:
        posture = robot.posture(np.asarray(position, dtype=float), on_unreachable="mark")
        if not bool(np.all(posture.reachable)):
            return False
        return not bool(np.any(robot.stiffness(posture).singular))
    except PkmstiffError:
        return False


def _points_ok(robot, positions) -> np.ndarray:
    """Vectorised :func:`_point_ok` over (n, 3) positions (falls back to one by one on errors)."""
    positions = np.asarray(positions, dtype=float).reshape(-1, 3)
    try:
        posture = robot.posture(positions, on_unreachable="mark")
        ok = np.array(posture.reachable, dtype=bool)
        if ok.any():
            sub = robot.posture(positions[ok])
            ok[ok] = ~np.asarray(robot.stiffness(sub).singular, dtype=bool)
        return ok
    except PkmstiffError:
        return np.array([_point_ok(robot, p) for p in positions], dtype=bool)


def home_point(robot) -> np.ndarray:
    """The tool point of the elements' ``initial`` values (mean over the chains' forward kinematics)."""
    from .kinematics import forward

    return np.mean([forward(c, c.initial).position[0] for c in robot.chains], axis=0)


def characteristic_points(robots, points=None) -> list:
    """The report's points: a list of (label, (3,) position).

    ``points`` given (an (n, 3) array, or a list of positions or (label, position) pairs): those,
    labelled Q0, Q1, ... unless labelled. Otherwise the Orthoglide's Q0, Q1, Q2 when every robot of
    ``robots`` reaches them at a non-singular posture, else points found in the workspace (see the
    module docstring) that every robot reaches."""
    robots = [_load_robot(r) for r in (robots if isinstance(robots, (list, tuple)) else [robots])]
    if points is not None:
        out = []
        for i, p in enumerate(points):
            if isinstance(p, (tuple, list)) and len(p) == 2 and isinstance(p[0], str):
                label, pos = p
            else:
                label, pos = f"Q{i}", p
            pos = np.asarray(pos, dtype=float)
            if pos.shape != (3,) or not np.isfinite(pos).all():
                raise PkmstiffError(f"point {label}: expected three finite coordinates, got {p!r}")
            out.append((str(label), pos))
        if not out:
            raise PkmstiffError("no characteristic points given")
        labels = [label for label, _ in out]
        dup = sorted({x for x in labels if labels.count(x) > 1})
        if dup:
            raise PkmstiffError(f"point labels must be unique; repeated: {', '.join(dup)}")
        return out
    defaults = [(label, np.array(p)) for label, p in ORTHOGLIDE_POINTS]
    P = np.array([p for _, p in defaults])
    if all(_points_ok(r, P).all() for r in robots):
        return defaults
    return _workspace_points(robots)


def _workspace_points(robots) -> list:
    def ok_all(P):
        P = np.atleast_2d(P)
        ok = np.ones(len(P), dtype=bool)
        for r in robots:
            ok &= _points_ok(r, P)
        return ok

    first = robots[0]
    candidates = [np.zeros(3), home_point(first)]
    center = next((c for c in candidates if ok_all(c)[0]), None)
    if center is None:  # search around the home point, nearest first
        h, L = candidates[1], first.length_scale
        g = np.linspace(-0.3, 0.3, 7) * L
        grid = h + np.stack(np.meshgrid(g, g, g, indexing="ij"), -1).reshape(-1, 3)
        grid = grid[np.argsort(np.linalg.norm(grid - h, axis=1))]
        ok = ok_all(grid)
        if not ok.any():
            raise PkmstiffError(
                "found no reachable non-singular point near the robot's home point "
                f"({', '.join(f'{v:.4g}' for v in h)}); give the points with --point X Y Z")
        center = grid[np.argmax(ok)]
    center = np.round(center, 2) + 0.0  # (no -0)
    out = [("Q0", center)]
    L = max(r.length_scale for r in robots)
    t = np.linspace(0.0, 1.0, 41)[1:] * L
    for label, sign in (("Q1", -1.0), ("Q2", 1.0)):
        d = sign * np.ones(3) / np.sqrt(3.0)
        ok = ok_all(center + t[:, None] * d)
        n_ok = len(ok) if ok.all() else int(np.argmin(ok))
        if n_ok == 0:
            continue
        q = np.round(center + 0.5 * t[n_ok - 1] * d, 2) + 0.0
        if ok_all(q)[0]:
            out.append((label, q))
    return out


def analyze_points(robot, points, displacement=DEFAULT_DISPLACEMENT, *, loaded_options=None) -> list:
    """Unloaded (and, with a ``displacement``, loaded) results at every point: PointAnalysis list.

    Each point is computed on its own so that a failure (unreachable, singular, loaded equilibrium
    not found) is reported at that point and does not stop the others."""
    from .errors import SingularStiffnessError

    out = []
    for label, pos in points:
        pa = PointAnalysis(label, np.asarray(pos, dtype=float))
        out.append(pa)
        try:
            posture = robot.posture(pa.position, on_unreachable="mark")
        except PkmstiffError as exc:
            pa.error = f"inverse kinematics failed: {exc}"
            continue
        pa.reachable = bool(np.all(posture.reachable))
        if not pa.reachable:
            pa.error = "unreachable"
            continue
        try:
            res = robot.stiffness(posture)
        except PkmstiffError as exc:
            pa.error = str(exc)
            continue
        pa.rank = int(res.rank)
        pa.stiffness = np.array(res.stiffness)
        if bool(res.singular):
            pa.error = f"singular posture (rank {pa.rank})"
            continue
        pa.compliance = np.array(res.compliance)
        if displacement is None:
            continue
        try:
            ld = robot.loaded(posture, displacement=np.asarray(displacement, dtype=float),
                              **(loaded_options or {}))
            pa.loaded_wrench = np.array(ld.wrench)
            pa.loaded_stable = bool(ld.stable)
            pa.loaded_iterations = int(ld.iterations)
            pa.loaded_compliance = np.array(ld.compliance)
        except SingularStiffnessError as exc:
            pa.loaded_error = f"loaded stiffness singular: {exc}"
        except PkmstiffError as exc:
            pa.loaded_error = f"loaded equilibrium not found: {exc}"
    return out


# ---------------------------------------------------------------------------------------------
# HTML pieces
# ---------------------------------------------------------------------------------------------
CSS = """
:root { --fg:#1d232b; --muted:#5b6673; --line:#d5dbe2; --accent:#1f5f99; --bg2:#f4f6f9; }
* { box-sizing: border-box; }
body { font-family: "DejaVu Sans", "Segoe UI", Helvetica, Arial, sans-serif; color: var(--fg);
       margin: 0; background: #fff; line-height: 1.45; font-size: 15px; }
main { max-width: 1180px; margin: 0 auto; padding: 24px 28px 60px; }
header.top { border-bottom: 3px solid var(--accent); margin-bottom: 18px; }
h1 { font-size: 1.7em; margin: 0 0 6px; }
h2 { font-size: 1.3em; margin: 34px 0 10px; padding-bottom: 4px; border-bottom: 1px solid var(--line);
     color: var(--accent); }
h3 { font-size: 1.08em; margin: 22px 0 8px; }
p.meta, .muted { color: var(--muted); font-size: 0.9em; }
nav.toc { background: var(--bg2); border: 1px solid var(--line); border-radius: 6px; padding: 8px 16px;
          font-size: 0.92em; margin: 12px 0 4px; }
nav.toc a { color: var(--accent); text-decoration: none; margin-right: 16px; white-space: nowrap; }
table { border-collapse: collapse; }
table.grid { margin: 8px 0 14px; font-size: 0.92em; }
table.grid th, table.grid td { border: 1px solid var(--line); padding: 5px 9px; vertical-align: middle; }
table.grid th { background: var(--bg2); font-weight: 600; text-align: left; }
table.grid td.num, table.grid th.num { text-align: right; font-variant-numeric: tabular-nums; }
table.grid tr.mode th { background: #e6eef7; color: var(--accent); text-align: left; }
table.compliance td.cell { text-align: center; }
table.mat { display: inline-table; margin: 2px auto; border-left: 2px solid var(--fg);
            border-right: 2px solid var(--fg); border-radius: 4px; }
table.mat td { border: none; padding: 1px 7px; text-align: right; font-variant-numeric: tabular-nums;
               font-family: "DejaVu Sans Mono", Menlo, Consolas, monospace; font-size: 0.92em; }
table.vec td { border: none; padding: 0 5px; text-align: right; font-variant-numeric: tabular-nums;
               font-family: "DejaVu Sans Mono", Menlo, Consolas, monospace; font-size: 0.92em; }
table.vec { display: inline-table; vertical-align: middle; }
.bad { color: #a1260d; }
.ok { color: #1c7a35; }
.note { background: #fff8e1; border-left: 4px solid #e0a800; padding: 6px 12px; margin: 10px 0;
        font-size: 0.92em; }
figure { margin: 14px 0 22px; }
figure img { max-width: 100%; height: auto; border: 1px solid var(--line); border-radius: 4px; }
figcaption { color: var(--muted); font-size: 0.88em; margin-top: 4px; }
.cols { display: flex; gap: 20px; flex-wrap: wrap; }
.cols > section { flex: 1 1 480px; min-width: 0; }
code, .mono { font-family: "DejaVu Sans Mono", Menlo, Consolas, monospace; font-size: 0.92em; }
.desc { max-width: 900px; }
footer { margin-top: 40px; color: var(--muted); font-size: 0.85em; border-top: 1px solid var(--line);
         padding-top: 8px; }
"""


def _e(text) -> str:
    return html.escape(str(text), quote=True)


def _num_cell(v, digits, scale=1.0, attrs="") -> str:
    """A <td> with the scaled, rounded value as text and the unscaled value in data-value."""
    shown = format_number(v * scale, digits)
    return f'<td data-value="{float(v)!r}" title="{float(v):.10g}"{attrs}>{shown}</td>'


def _matrix_html(B, scale, digits, **data) -> str:
    B = _clean_block(B)
    attrs = "".join(f' data-{k}="{_e(v)}"' for k, v in data.items())
    rows = "".join("<tr>" + "".join(_num_cell(v, digits, scale) for v in row) + "</tr>" for row in B)
    return f'<table class="mat"{attrs} data-scale="{scale:g}">{rows}</table>'


def _vector_html(v, digits, **data) -> str:
    attrs = "".join(f' data-{k}="{_e(x)}"' for k, x in data.items())
    cells = "".join(_num_cell(x, digits) for x in v)
    return f'<table class="vec"{attrs}><tr>{cells}</tr></table>'


def _position_text(p, unit) -> str:
    p = np.asarray(p, dtype=float)
    p = p + 0.0  # no "-0.00"
    if np.all(p == p[0]):
        return f"x, y, z = {p[0]:.2f} {unit}"
    return f"(x, y, z) = ({', '.join(f'{v:.2f}' for v in p)}) {unit}"


def _units(robot):
    L = robot.units.get("length", "mm")
    F = robot.units.get("force", "N")
    return L, F


def _robot_description(robot) -> str | None:
    """The robot file's ``description:`` (the Robot object does not keep it)."""
    src = getattr(robot, "source", None)
    if not src:
        return None
    from .robotfile import read_yaml

    try:
        data = read_yaml(src)  # the reader's limits (size, nesting, aliases) apply here too
    except PkmstiffError:  # informative only: the robot was read from it before
        return None
    d = data.get("description") if isinstance(data, dict) else None
    return " ".join(str(d).split()) if d else None


def _spring_text(chain, block, L, F) -> str:
    K = np.asarray(block.stiffness, dtype=float)
    if K.shape == (1, 1):
        var = chain.variables[chain.theta[block.theta[0]]]
        unit = f"{F}/{L}" if var.prismatic else f"{F} {L}/rad"
        return f"{format_number(K[0, 0], 4)} {unit}"
    d = np.diag(K)
    tr = ", ".join(format_number(v, 3) for v in d[:3])
    rot = ", ".join(format_number(v, 3) for v in d[3:])
    coupled = np.abs(K - np.diag(d)).max() > 1e-9 * np.abs(K).max()
    text = f"diag T ({tr}) {F}/{L}; R ({rot}) {F} {L}/rad"
    if coupled:
        text += "; with coupling terms"
    if block.depends_on is not None:
        text += " (posture dependent; value at the initial posture)"
    return text


def _summary_html(robot, rid) -> str:
    L, F = _units(robot)
    parts = [f'<section class="summary" id="model-{rid}">']
    desc = _robot_description(robot)
    src = getattr(robot, "source", None)
    parts.append('<table class="grid">')
    parts.append(f"<tr><th>Name</th><td>{_e(robot.name)}</td></tr>")
    if src:
        parts.append(f'<tr><th>File</th><td class="mono">{_e(src)}</td></tr>')
    parts.append(f"<tr><th>Units</th><td>length {_e(L)}, force {_e(F)}, angles rad</td></tr>")
    parts.append(f"<tr><th>Chains</th><td>{len(robot.chains)}</td></tr>")
    parts.append(f"<tr><th>Length scale</th><td>{robot.length_scale:.4g} {_e(L)}</td></tr>")
    parts.append("</table>")
    if desc:
        parts.append(f'<p class="desc muted">{_e(desc)}</p>')
    parts.append('<table class="grid chains"><tr><th>Chains</th><th>Elements (base to tool)</th>'
                 '<th class="num">actuated</th><th class="num">passive</th>'
                 '<th class="num">spring vars</th><th>Springs</th></tr>')
    groups = {}  # chains with the same elements and springs share a row (e.g. the Orthoglide's)
    for c in robot.chains:
        key = (tuple((el.kind, el.label) for el in c.elements),
               tuple((b.name, b.kind, np.asarray(b.stiffness).tobytes()) for b in c.springs))
        groups.setdefault(key, []).append(c)
    for chains in groups.values():
        c = chains[0]
        elements = " &rarr; ".join(
            f"<span title=\"{_e(el.kind)}\">{_e(el.label)}</span>" for el in c.elements
            if el.kind != "fixed")
        springs = ", ".join(f"{_e(b.name)} ({_e(b.kind)})" for b in c.springs)
        names = ", ".join(_e(ch.name) for ch in chains)
        parts.append(f"<tr><td>{names}</td><td>{elements}</td><td class=\"num\">{len(c.actuated)}"
                     f"</td><td class=\"num\">{len(c.passive)}</td><td class=\"num\">{len(c.theta)}</td>"
                     f"<td>{springs}</td></tr>")
    parts.append("</table>")
    # springs, one row per distinct spring (same name, kind and stiffness in several chains)
    seen = {}
    for c in robot.chains:
        for b in c.springs:
            key = (b.name, b.kind, np.asarray(b.stiffness).tobytes())
            if key in seen:
                seen[key][1].append(c.name)
            else:
                seen[key] = (_spring_text(c, b, L, F), [c.name], b)
    parts.append('<table class="grid springs"><tr><th>Spring</th><th>Kind</th><th>Size</th>'
                 '<th>Stiffness</th><th>Chains</th></tr>')
    for (name, kind, _), (text, chains, b) in seen.items():
        k = len(b.theta)
        parts.append(f"<tr><td>{_e(name)}</td><td>{_e(kind)}</td><td>{k}-dof</td><td>{_e(text)}</td>"
                     f"<td>{_e(', '.join(chains))}</td></tr>")
    parts.append("</table></section>")
    return "\n".join(parts)


def _cell_message(pa: PointAnalysis, loaded: bool) -> str:
    msg = pa.error if not loaded or pa.error else pa.loaded_error
    return f'<span class="bad">{_e(msg or "not computed")}</span>'


def _compliance_table_html(ra: RobotAnalysis, rid, digits) -> str:
    robot = ra.robot
    L, F = _units(robot)
    pts = ra.points
    head = "".join(f'<th class="point">Point {_e(p.label)}<br><span class="muted">'
                   f"{_e(_position_text(p.position, L))}</span></th>" for p in pts)
    rows = [f'<table class="grid compliance" data-robot="{rid}"><tr><th>Manipulator position</th>'
            f"{head}</tr>"]
    blocks = ((f"k<sub>tran</sub> &middot; 10<sup>4</sup> [{_e(L)}/{_e(F)}]", "tran", slice(0, 3),
               TRAN_SCALE),
              (f"k<sub>rot</sub> &middot; 10<sup>7</sup> [rad/({_e(F)}&middot;{_e(L)})]", "rot",
               slice(3, 6), ROT_SCALE))
    modes = [("unloaded", "Unloaded mode")]
    if ra.displacement is not None:
        d = ", ".join(f"{v:g}" for v in ra.displacement)
        modes.append(("loaded", f"Loaded mode, &Delta;t = ({_e(d)})"))
    n = len(pts) + 1
    for mode, title in modes:
        rows.append(f'<tr class="mode"><th colspan="{n}">{title}</th></tr>')
        for name, key, b, scale in blocks:
            cells = []
            for p in pts:
                C = p.compliance if mode == "unloaded" else p.loaded_compliance
                if C is None:
                    cells.append(f'<td class="cell">{_cell_message(p, mode == "loaded")}</td>')
                else:
                    cells.append('<td class="cell">' + _matrix_html(
                        C[b, b], scale, digits, robot=rid, point=p.label, mode=mode, block=key)
                        + "</td>")
            rows.append(f"<tr><th>{name}</th>{''.join(cells)}</tr>")
    if ra.displacement is not None:
        cells = []
        for p in pts:
            if p.loaded_compliance is None or p.compliance is None:
                cells.append('<td class="cell muted">-</td>')
                continue
            rel = []
            for b in (slice(0, 3), slice(3, 6)):
                d0, d1 = np.diag(p.compliance[b, b]), np.diag(p.loaded_compliance[b, b])
                rel.append(100.0 * (d1 / d0 - 1.0))
            stable = ('<span class="ok">stable</span>' if p.loaded_stable
                      else '<span class="bad">UNSTABLE</span>')
            cells.append(
                f'<td class="cell" data-robot="{rid}" data-point="{_e(p.label)}">diagonal change: '
                f"tran {', '.join(f'{v:+.1f}%' for v in rel[0])}<br>"
                f"rot {', '.join(f'{v:+.1f}%' for v in rel[1])}<br>"
                f"{stable}, {p.loaded_iterations} iterations</td>")
        rows.append(f"<tr><th>Loaded vs unloaded</th>{''.join(cells)}</tr>")
    rows.append("</table>")
    return "\n".join(rows)


def _wrench_table_html(analyses, digits) -> str:
    ra0 = analyses[0]
    L, F = _units(ra0.robot)
    d = ", ".join(f"{v:g}" for v in ra0.displacement)
    head = "".join(f"<th>Point {_e(p.label)}<br><span class=\"muted\">"
                   f"{_e(_position_text(p.position, L))}</span></th>" for p in ra0.points)
    rows = [f'<table class="grid wrenches"><caption class="muted" style="caption-side:top;'
            f'text-align:left">Wrenches of the loaded mode (&Delta;t = ({_e(d)})), world frame '
            f"at the tool point</caption><tr><th>Manipulator</th>{head}</tr>"]
    wd = max(digits + 1, 4)
    for rid, ra in enumerate(analyses):
        Lr, Fr = _units(ra.robot)
        cells = []
        for p in ra.points:
            if p.loaded_wrench is None:
                cells.append(f"<td>{_cell_message(p, True)}</td>")
                continue
            w = p.loaded_wrench
            cells.append(
                f"<td>F = {_vector_html(w[:3], wd, robot=rid, point=p.label, quantity='F')} {_e(Fr)}"
                f"<br>M = {_vector_html(w[3:], wd, robot=rid, point=p.label, quantity='M')} "
                f"{_e(Fr)}&middot;{_e(Lr)}</td>")
        rows.append(f"<tr><th>{_e(ra.robot.name)}</th>{''.join(cells)}</tr>")
    rows.append("</table>")
    return "\n".join(rows)


def _ratio_table_html(a: RobotAnalysis, b: RobotAnalysis, digits) -> str:
    """Compliance ratios robot A / robot B (diagonal means of the blocks) at every point."""
    L, F = _units(a.robot)
    rows = ['<table class="grid ratios"><tr><th>Point</th><th>Mode</th>'
            f"<th class=\"num\">mean diag k_tran A<br>[10<sup>-4</sup> {_e(L)}/{_e(F)}]</th>"
            f"<th class=\"num\">mean diag k_tran B</th><th class=\"num\">ratio A/B</th>"
            f"<th class=\"num\">mean diag k_rot A<br>[10<sup>-7</sup> rad/({_e(F)}&middot;{_e(L)})]</th>"
            "<th class=\"num\">mean diag k_rot B</th><th class=\"num\">ratio A/B</th></tr>"]
    for pa, pb in zip(a.points, b.points):
        for mode in ("unloaded", "loaded"):
            Ca = pa.compliance if mode == "unloaded" else pa.loaded_compliance
            Cb = pb.compliance if mode == "unloaded" else pb.loaded_compliance
            if mode == "loaded" and a.displacement is None:
                continue
            if Ca is None or Cb is None:
                rows.append(f"<tr><td>{_e(pa.label)}</td><td>{mode}</td>"
                            '<td colspan="6" class="muted">not available at this point</td></tr>')
                continue
            cells = []
            for sl, scale in ((slice(0, 3), TRAN_SCALE), (slice(3, 6), ROT_SCALE)):
                ma, mb = np.diag(Ca[sl, sl]).mean(), np.diag(Cb[sl, sl]).mean()
                cells += [_num_cell(ma, digits, scale, ' class="num"'),
                          _num_cell(mb, digits, scale, ' class="num"'),
                          f'<td class="num"><b>{format_number(ma / mb, 3)}</b></td>']
            rows.append(f"<tr><td>{_e(pa.label)}</td><td>{mode}</td>{''.join(cells)}</tr>")
    rows.append("</table>")
    return "\n".join(rows)


# ---------------------------------------------------------------------------------------------
# figures
# ---------------------------------------------------------------------------------------------
def _png_data_uri(fig, dpi=110) -> str:
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=dpi, metadata={"Software": None})
    _close(fig)
    return "data:image/png;base64," + base64.b64encode(buf.getvalue()).decode("ascii")


def _close(fig):
    try:
        import matplotlib.pyplot as plt

        plt.close(fig)
    except Exception:  # noqa: BLE001 - a Figure made without pyplot needs no closing
        pass


def _figure_html(fig, caption, fid) -> str:
    uri = _png_data_uri(fig)
    return (f'<figure id="{_e(fid)}"><img src="{uri}" alt="{_e(caption)}">'
            f"<figcaption>{_e(caption)}</figcaption></figure>")


def _new_figure(w, h):
    from matplotlib.figure import Figure

    return Figure(figsize=(w, h), layout="constrained")


def _diagonal_bars_figure(analyses):
    """Diagonal compliances at the points, one bar group per point and robot (log scale)."""
    fig = _new_figure(10.5, 3.9)
    axes = fig.subplots(1, 2)
    labels = [p.label for p in analyses[0].points]
    x = np.arange(len(labels))
    two = len(analyses) > 1
    width = 0.8 / (3 * len(analyses))
    colours = ["#1f5f99", "#4f8fc9", "#9cc3e6", "#b5521b", "#e08b4f", "#f2c29b"]
    L, F = _units(analyses[0].robot)
    blocks = ((slice(0, 3), TRAN_SCALE, "k_tran x 1e4", f"{L}/{F}"),
              (slice(3, 6), ROT_SCALE, "k_rot x 1e7", f"rad/({F} {L})"))
    for ax, (sl, scale, title, unit) in zip(axes, blocks):
        k = 0
        for rid, ra in enumerate(analyses):
            for j, axis in enumerate("xyz"):
                vals = [p.compliance[sl, sl][j, j] * scale if p.ok else np.nan for p in ra.points]
                name = f"{'AB'[rid]}: " if two else ""
                ax.bar(x - 0.4 + (k + 0.5) * width, vals, width, color=colours[(3 * rid + j) % 6],
                       label=f"{name}{axis}{axis}")
                k += 1
        ax.set_xticks(x, labels)
        vals = np.array([p.compliance[sl, sl].diagonal() * scale for ra in analyses
                         for p in ra.points if p.ok]).ravel()
        if len(vals) and vals.min() > 0 and vals.max() / vals.min() > 30:
            ax.set_yscale("log")
        ax.set_axisbelow(True)
        ax.grid(axis="y", which="major", alpha=0.4)
        ax.set_title(f"{title} [{unit}], unloaded, diagonal"
                     + (" (log scale)" if ax.get_yscale() == "log" else ""), fontsize=10)
    handles, names = axes[0].get_legend_handles_labels()
    fig.legend(handles, names, loc="outside lower center", ncol=len(names), fontsize=8, frameon=False)
    return fig


def _figures_html(analyses, options) -> str:
    try:
        import matplotlib  # noqa: F401
    except ImportError:
        return ('<p class="note">Figures omitted: matplotlib is not installed '
                "(<code>pip install matplotlib</code>).</p>")
    parts = []
    if any(p.ok for ra in analyses for p in ra.points):
        names = " (A) and ".join(ra.robot.name for ra in analyses) + (" (B)" if len(analyses) > 1 else "")
        parts.append(_figure_html(_diagonal_bars_figure(analyses),
                                  f"Diagonal compliances at the characteristic points: {names}",
                                  "fig-diagonals"))
    if options.get("maps", True):
        parts.append(_maps_html(analyses, options))
    return "\n".join(parts)


def map_extent(points, length_scale) -> tuple:
    """The in-plane square of the report's maps: the x-y box of the characteristic points, enlarged
    by 20 % on each side (at least +-0.3 length scales around them when they coincide in x-y)."""
    P = np.array([p for _, p in points], dtype=float)
    lo, hi = P[:, :2].min(axis=0), P[:, :2].max(axis=0)
    c, half = 0.5 * (lo + hi), 0.5 * float((hi - lo).max())
    half = 1.2 * half if half > 0 else 0.3 * float(length_scale)
    return (c[0] - half, c[0] + half, c[1] - half, c[1] + half)


def _map_stats_html(maps, names) -> str:
    stats = [m.statistics(names) for m in maps]
    two = len(maps) > 1
    head = "".join(f"<th class=\"num\">{w}{' ' + 'AB'[i] if two else ''}</th>"
                   for i in range(len(maps)) for w in ("min", "mean", "max"))
    rows = [f'<table class="grid mapstats"><tr><th>Index</th><th>Unit</th>{head}</tr>']
    for name in names:
        cells = "".join(f'<td class="num">{format_number(getattr(st[name], w), 3)}</td>'
                        for st in stats for w in ("min", "mean", "max"))
        rows.append(f"<tr><td><code>{_e(name)}</code></td><td>{_e(maps[0].unit(name))}</td>{cells}</tr>")
    rows.append("</table>")
    counts = []
    for i, m in enumerate(maps):
        c = m.counts()
        counts.append(f"{'AB'[i] + ': ' if two else ''}{len(m)} points, {c['ok']} valid, "
                      f"{c['unreachable']} unreachable, {c['singular']} singular")
    return "\n".join(rows) + f'<p class="muted">{_e("; ".join(counts))}.</p>'


def _maps_html(analyses, options) -> str:
    """Workspace colour maps on the plane z = z(Q0), compliance ellipsoids at the points and, for
    two robots, side-by-side comparisons on one colour scale (:mod:`pkmstiff.maps`,
    :mod:`pkmstiff.plots`)."""
    from .maps import plane_grid, stiffness_map
    from .plots import plot_compare, plot_ellipsoids, plot_plane

    pts = [(p.label, p.position) for p in analyses[0].points]
    robots = [ra.robot for ra in analyses]
    z0 = float(pts[0][1][2])
    extent = map_extent(pts, max(r.length_scale for r in robots))
    n = options.get("map_n", 31)
    plane = f"z={z0!r}"
    L = _units(robots[0])[0]
    parts = [f"<h3>Workspace maps on the plane z = {z0:g} {_e(L)}</h3>",
             f'<p class="muted">{n} &times; {n} grid, x {extent[0]:.4g} to {extent[1]:.4g}, '
             f"y {extent[2]:.4g} to {extent[3]:.4g} {_e(L)}, platform rotation 0. Grey: unreachable "
             "(the black line is the workspace boundary); red crosses: singular postures. "
             "<code>c_tran_max</code>: largest deflection per unit force (largest eigenvalue of "
             "k<sub>tran</sub>); <code>c_rot_max</code>: largest rotation per unit moment.</p>"]
    try:
        grid = plane_grid(plane, extent, n)
        maps = [stiffness_map(r, grid, matrices=("compliance",)) for r in robots]
    except PkmstiffError as exc:
        return parts[0] + f'<p class="note">Maps not computed: {_e(exc)}</p>'
    for ra, m in zip(analyses, maps):
        ra.maps["plane"] = m
    figs = []
    names = ("c_tran_max", "c_rot_max")
    try:
        if len(maps) == 2:
            for name in names:
                figs.append((plot_compare(maps[0], maps[1], name),
                             f"{name} of A and B on one colour scale, and the ratio A/B", name))
        else:
            for name in names:
                figs.append((plot_plane(maps[0], name), f"{name} of {robots[0].name}", name))
    except PkmstiffError as exc:
        parts.append(f'<p class="note">Map figures not drawn: {_e(exc)}</p>')
    html_figs = [_figure_html(fig, caption, f"fig-map-{name}") for fig, caption, name in figs]
    if len(maps) == 1:  # two square maps fit side by side
        parts.append('<div class="cols">' + "".join(f"<section>{h}</section>" for h in html_figs)
                     + "</div>")
    else:
        parts.extend(html_figs)
    parts.append(_map_stats_html(maps, ("c_tran_max", "c_rot_max", "k_tran_min", "k_tran_cond",
                                        "c_tx", "c_rx")))
    # ellipsoids at the characteristic points
    parts.append("<h3>Compliance ellipsoids at the characteristic points</h3>")
    ell = []
    # one magnification for all robots, so that the ellipsoids compare at a glance: the largest
    # semi-axis drawn is 40 % of the smallest distance between the points
    P_all = [np.array([p.position for p in ra.points if p.ok]) for ra in analyses]
    w_max = max([np.abs(np.linalg.eigvalsh(p.compliance[:3, :3])).max()
                 for ra in analyses for p in ra.points if p.ok] or [0.0])
    P_ok = np.concatenate([P for P in P_all if len(P)]) if any(len(P) for P in P_all) else None
    spacing = 1.0
    if P_ok is not None and len(P_ok) > 1:
        d = np.linalg.norm(P_ok[:, None] - P_ok[None], axis=2)
        d = d[d > 0]
        spacing = float(d.min()) if d.size else 1.0
    scale = 0.4 * spacing / w_max if w_max > 0 else None
    drawn = [(i, ra, P) for i, (ra, P) in enumerate(zip(analyses, P_all)) if len(P)]
    if drawn:
        fig = _new_figure(6.4 * len(drawn), 5.4)
        axes = [fig.add_subplot(1, len(drawn), k + 1, projection="3d") for k in range(len(drawn))]
        try:
            for ax, (i, ra, P) in zip(axes, drawn):
                tag = f"{'AB'[i]}: " if len(analyses) == 2 else ""
                plot_ellipsoids(ra.robot, P, scale=scale, ax=ax,
                                title=f"{tag}{ra.robot.name}\ntranslational compliance ellipsoids")
            lims = [np.array([ax.get_xlim3d(), ax.get_ylim3d(), ax.get_zlim3d()]) for ax in axes]
            lo = np.min([lim[:, 0] for lim in lims], axis=0)
            hi = np.max([lim[:, 1] for lim in lims], axis=0)
            for ax in axes:  # the same box for both robots
                ax.set_xlim3d(lo[0], hi[0])
                ax.set_ylim3d(lo[1], hi[1])
                ax.set_zlim3d(lo[2], hi[2])
                ax.set_box_aspect(hi - lo)
            F = _units(robots[0])[1]
            ell.append(_figure_html(
                fig, "Deflection of the tool point under all unit forces (moments zero) at "
                + ", ".join(p.label for p in analyses[0].points if p.ok)
                + f" ({L} per {F}), magnified {scale:.3g} times"
                + (", the same magnification and axes for both robots" if len(drawn) == 2 else "")
                + "; coloured by c_tran_max", "fig-ellipsoids"))
        except PkmstiffError as exc:
            _close(fig)
            ell.append(f'<p class="note">Ellipsoids not drawn: {_e(exc)}</p>')
    parts.extend(ell)
    return "\n".join(parts)


# ---------------------------------------------------------------------------------------------
# page
# ---------------------------------------------------------------------------------------------
def build_report(robots, *, points=None, displacement=DEFAULT_DISPLACEMENT, maps=True, map_n=31,
                 digits=3, title=None, loaded_options=None) -> str:
    """The report as an HTML string.

    Parameters
    ----------
    robots : a Robot or robot file path, or a list of one or two
    points : characteristic points (see :func:`characteristic_points`); default automatic
    displacement : (6,) prescribed platform displacement of the loaded mode (length unit and rad,
        world frame), or None to leave the loaded mode out
    maps : include the workspace maps (the slowest part)
    map_n : grid points per side of the maps
    digits : significant digits of the printed compliances
    title : page title (default from the robot names)
    loaded_options : keyword arguments for :meth:`Robot.loaded` (e.g. ``method``, ``steps``)
    """
    if not isinstance(robots, (list, tuple)):
        robots = [robots]
    if not 1 <= len(robots) <= 2:
        raise PkmstiffError(f"a report takes one or two robots, got {len(robots)}")
    robots = [_load_robot(r) for r in robots]
    if displacement is not None:
        displacement = np.asarray(displacement, dtype=float)
        if displacement.shape != (6,) or not np.isfinite(displacement).all():
            raise PkmstiffError("the displacement must be six finite numbers (dx dy dz rx ry rz)")
    if not 1 <= int(digits) <= 12:
        raise PkmstiffError(f"digits must be between 1 and 12, got {digits}")
    pts = characteristic_points(robots, points)
    analyses = [RobotAnalysis(r, analyze_points(r, pts, displacement, loaded_options=loaded_options),
                              displacement) for r in robots]
    options = {"maps": maps, "map_n": int(map_n), "digits": int(digits)}
    two = len(robots) == 2
    if title is None:
        title = (f"Stiffness comparison: {robots[0].name} vs {robots[1].name}" if two
                 else f"Stiffness report: {robots[0].name}")
    return _page(title, analyses, pts, options)


def _page(title, analyses, pts, options) -> str:
    from . import __version__

    digits = options["digits"]
    two = len(analyses) == 2
    letters = "AB" if two else [""]
    toc = ['<a href="#models">Models</a>', '<a href="#tables">Compliance tables</a>']
    if analyses[0].displacement is not None:
        toc.append('<a href="#wrenches">Loaded-mode wrenches</a>')
    if two:
        toc.append('<a href="#comparison">Comparison</a>')
    toc.append('<a href="#figures">Figures</a>')
    L0, _ = _units(analyses[0].robot)
    pt_text = "; ".join(f"{label} = ({', '.join(f'{v + 0.0:g}' for v in p)})" for label, p in pts)
    now = datetime.datetime.now().strftime("%Y-%m-%d %H:%M")
    body = [f'<header class="top"><h1>{_e(title)}</h1>'
            f'<p class="meta">pkmstiff {__version__} &middot; virtual joint method &middot; '
            f"generated {now} &middot; characteristic points {_e(pt_text)} {_e(L0)}, rotation 0</p>"
            f'<nav class="toc">{"".join(toc)}</nav></header>']
    # models
    body.append('<h2 id="models">Models</h2>')
    body.append('<div class="cols">' if two else "<div>")
    for rid, ra in enumerate(analyses):
        tag = f" ({letters[rid]})" if two else ""
        body.append(f"<section><h3>{_e(ra.robot.name)}{tag}</h3>{_summary_html(ra.robot, rid)}"
                    "</section>")
    body.append("</div>")
    if two and analyses[0].robot.units != analyses[1].robot.units:
        body.append('<p class="note">The two robot files use different units: compare with care.</p>')
    # tables
    body.append('<h2 id="tables">Compliance tables</h2>')
    body.append('<p class="muted">Translational (k<sub>tran</sub>) and rotational (k<sub>rot</sub>) '
                "3&times;3 blocks of the Cartesian compliance C = K<sup>-1</sup> at the tool point, "
                "world frame, scaled as in the paper's Tables 1-2. Hover a number for its unscaled "
                "value; entries below 1e-10 of their block's largest entry (round-off) print as 0.</p>")
    for rid, ra in enumerate(analyses):
        n_tab = rid + 1
        tag = f" ({letters[rid]})" if two else ""
        body.append(f"<h3>Table {n_tab}: translational and rotational compliance of "
                    f"{_e(ra.robot.name)}{tag}</h3>")
        body.append(_compliance_table_html(ra, rid, digits))
    if analyses[0].displacement is not None:
        body.append(f'<h2 id="wrenches">Table {len(analyses) + 1}: wrenches for the loaded mode</h2>')
        body.append(_wrench_table_html(analyses, digits))
    if two:
        a, b = analyses
        body.append('<h2 id="comparison">Comparison</h2>')
        body.append(f"<p>A = {_e(a.robot.name)}, B = {_e(b.robot.name)}. Ratios of the mean diagonal "
                    "compliance (A/B): a ratio above 1 means B is stiffer.</p>")
        body.append(_ratio_table_html(a, b, digits))
    body.append('<h2 id="figures">Figures</h2>')
    body.append(_figures_html(analyses, options))
    body.append("<footer>Generated by <code>pkmstiff report</code>. Self-contained page: no network "
                "access is needed to view it.</footer>")
    return ("<!DOCTYPE html>\n<html lang=\"en\">\n<head>\n<meta charset=\"utf-8\">\n"
            "<meta name=\"viewport\" content=\"width=device-width, initial-scale=1\">\n"
            f"<title>{_e(title)}</title>\n<style>{CSS}</style>\n</head>\n<body>\n<main>\n"
            + "\n".join(body) + "\n</main>\n</body>\n</html>\n")


def write_report(output, robots, **options) -> Path:
    """Build the report (:func:`build_report` options) and write it to ``output``; returns the path."""
    output = Path(output)
    if output.parent and not output.parent.exists():
        raise PkmstiffError(f"cannot write {output}: directory {output.parent} does not exist")
    if output.is_dir():
        raise PkmstiffError(f"cannot write {output}: it is a directory")
    text = build_report(robots, **options)
    try:
        output.write_text(text, encoding="utf-8")
    except OSError as exc:
        raise PkmstiffError(f"cannot write {output}: {exc.strerror or exc}") from None
    return output
