"""The report's tables in the layout of the paper: compliance blocks per point (Tables 1-2),
loaded-mode wrenches (Table 3) and the compliance ratios of two robots."""

from __future__ import annotations

import numpy as np

from .analysis import PointAnalysis, RobotAnalysis
from .markup import (ROT_SCALE, TRAN_SCALE, _e, _matrix_html, _num_cell, _position_text, _units,
                     _vector_html, format_number)

__all__: list = []


def _cell_message(pa: PointAnalysis, loaded: bool) -> str:
    """Why a cell has no numbers (the point's error, or its loaded mode's)."""
    msg = pa.error if not loaded or pa.error else pa.loaded_error
    return f'<span class="bad">{_e(msg or "not computed")}</span>'


def _compliance_table_html(ra: RobotAnalysis, rid, digits) -> str:
    """One robot's compliance table: the k_tran and k_rot blocks at every point, unloaded and (with
    a displacement) loaded, and the loaded-vs-unloaded change of the diagonals."""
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
    if ra.load is not None:
        modes.append(("loaded", f"Loaded mode, {ra.load.title()}"))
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
    if ra.load is not None:
        rows.append(_loading_change_row(ra, rid))
    rows.append("</table>")
    return "\n".join(rows)


def _loading_change_row(ra: RobotAnalysis, rid) -> str:
    """The "Loaded vs unloaded" row: diagonal changes in percent, stability and iterations."""
    cells = []
    for p in ra.points:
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
    return f"<tr><th>Loaded vs unloaded</th>{''.join(cells)}</tr>"


def _per_point_table(analyses, css, caption, cell) -> str:
    """A table of every robot (rows) at every point (columns, headed by the first robot's
    points): ``cell(robot index, analysis, point)`` gives each cell's HTML (a ``<td>``)."""
    L, _ = _units(analyses[0].robot)
    head = "".join(f"<th>Point {_e(p.label)}<br><span class=\"muted\">"
                   f"{_e(_position_text(p.position, L))}</span></th>" for p in analyses[0].points)
    rows = [f'<table class="grid {css}"><caption class="muted" style="caption-side:top;'
            f'text-align:left">{caption}</caption><tr><th>Manipulator</th>{head}</tr>']
    for rid, ra in enumerate(analyses):
        cells = "".join(cell(rid, ra, p) for p in ra.points)
        rows.append(f"<tr><th>{_e(ra.robot.name)}</th>{cells}</tr>")
    rows.append("</table>")
    return "\n".join(rows)


def _wrench_table_html(analyses, digits) -> str:
    """The loaded mode's wrenches (F, M) of every robot at every point (the paper's Table 3) for a
    prescribed displacement; under gravity the external wrench besides the weights."""
    ra0 = analyses[0]
    besides = (", the external wrench besides the weights" if ra0.load.gravity is not None else "")
    wd = max(digits + 1, 4)

    def cell(rid, ra, p):
        if p.loaded_wrench is None:
            return f"<td>{_cell_message(p, True)}</td>"
        Lr, Fr = _units(ra.robot)
        w = p.loaded_wrench
        return (f"<td>F = {_vector_html(w[:3], wd, robot=rid, point=p.label, quantity='F')} "
                f"{_e(Fr)}<br>M = "
                f"{_vector_html(w[3:], wd, robot=rid, point=p.label, quantity='M')} "
                f"{_e(Fr)}&middot;{_e(Lr)}</td>")

    return _per_point_table(analyses, "wrenches", f"Wrenches of the loaded mode "
                            f"({ra0.load.title()}){besides}, world frame at the tool point", cell)


def _deflection_table_html(analyses, digits) -> str:
    """The direct problem's deflections of every robot at every point: the platform's
    translation dp and rotation (rotation vector) at the loaded equilibrium from the unloaded
    pose, and |dp|, world frame at the tool point."""
    wd = max(digits + 1, 4)

    def cell(rid, ra, p):
        if p.loaded_displacement is None:
            return f"<td>{_cell_message(p, True)}</td>"
        Lr, _ = _units(ra.robot)
        t = p.loaded_displacement
        return (f"<td>d = {_vector_html(t[:3], wd, robot=rid, point=p.label, quantity='d')} "
                f"{_e(Lr)}<br>&phi; = "
                f"{_vector_html(t[3:], wd, robot=rid, point=p.label, quantity='phi')} rad<br>"
                f"|d| = <span data-value=\"{float(np.linalg.norm(t[:3]))!r}\" data-robot=\"{rid}\" "
                f"data-point=\"{_e(p.label)}\" data-quantity=\"|d|\">"
                f"{format_number(np.linalg.norm(t[:3]), wd)}</span> {_e(Lr)}</td>")

    return _per_point_table(analyses, "deflections", f"Deflection under the load "
                            f"({analyses[0].load.title()}): the platform's translation d and "
                            "rotation &phi; (rotation vector) from the unloaded pose, world frame "
                            "at the tool point", cell)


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
            if mode == "loaded" and a.load is None:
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
