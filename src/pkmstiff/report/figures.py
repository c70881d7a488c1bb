"""The report's figures: matplotlib figures embedded as base64 PNG, the bar chart of the diagonal
compliances at the points, colour maps of the compliance on the plane z = z(Q0) (for two robots
side by side on one colour scale, with their ratio) with their statistics, and the compliance
ellipsoids at the characteristic points (:mod:`pkmstiff.maps`, :mod:`pkmstiff.plots`).

matplotlib is optional: without it the report's figures section is :data:`NO_MATPLOTLIB`."""

from __future__ import annotations

import base64
import io

import numpy as np

from .._util.optional import require
from ..errors import PkmstiffError
from ..plots import OUT_OF_LIMITS_COLOR, OUT_OF_LIMITS_COLOR_NAME, OUT_OF_LIMITS_LABEL
from .markup import ROT_SCALE, TRAN_SCALE, _e, _units, format_number

__all__ = ["map_extent"]

#: the figures section when matplotlib is not installed
NO_MATPLOTLIB = ('<p class="note">Figures omitted: matplotlib is not installed '
                 "(<code>pip install matplotlib</code>).</p>")
#: the indices drawn as maps, and those whose statistics the report tabulates
MAP_FIGURES = ("c_tran_max", "c_rot_max")
MAP_STATISTICS = ("c_tran_max", "c_rot_max", "k_tran_min", "k_tran_cond", "c_tx", "c_rx")


def _png_data_uri(fig, dpi=110) -> str:
    """``fig`` as a ``data:image/png;base64`` URI (no software metadata, so the bytes do not
    depend on the matplotlib version's name); closes the figure."""
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=dpi, metadata={"Software": None})
    _close(fig)
    return "data:image/png;base64," + base64.b64encode(buf.getvalue()).decode("ascii")


def _close(fig):
    """Close ``fig`` in pyplot if pyplot knows it."""
    try:
        import matplotlib.pyplot as plt

        plt.close(fig)
    except Exception:  # noqa: BLE001 - a Figure made without pyplot needs no closing
        pass


def _figure_html(fig, caption, fid) -> str:
    """``fig`` as an HTML ``<figure>`` with ``caption`` and id ``fid``."""
    uri = _png_data_uri(fig)
    return (f'<figure id="{_e(fid)}"><img src="{uri}" alt="{_e(caption)}">'
            f"<figcaption>{_e(caption)}</figcaption></figure>")


def _new_figure(w, h):
    """A new constrained-layout :class:`matplotlib.figure.Figure` of ``w`` x ``h`` inches."""
    figure = require("matplotlib.figure", "plot", "the report's figures", package="matplotlib")
    return figure.Figure(figsize=(w, h), layout="constrained")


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
        ax.set_xticks(x, [_point_label(label, ra_points, two) for label, ra_points
                          in zip(labels, zip(*(ra.points for ra in analyses)))])
        _colour_out_of_limits_ticks(ax, zip(*(ra.points for ra in analyses)))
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


def _point_label(label, point_analyses, two) -> str:
    """A bar group's tick label: the point's, and below it ``out of joint limits`` (with the robots,
    A / B, for two) where some robot reaches it only with a joint outside its limits (no bars)."""
    out = [i for i, p in enumerate(point_analyses) if p.out_of_limits]
    if not out:
        return label
    who = f" ({', '.join('AB'[i] for i in out)})" if two else ""
    return f"{label}\n{OUT_OF_LIMITS_LABEL}{who}"


def _colour_out_of_limits_ticks(ax, per_point) -> None:
    """The tick labels of the points out of some robot's joint limits in the plots' colour for
    them (:data:`pkmstiff.plots.OUT_OF_LIMITS_COLOR`)."""
    for tick, point_analyses in zip(ax.get_xticklabels(), per_point):
        if any(p.out_of_limits for p in point_analyses):
            tick.set_color(OUT_OF_LIMITS_COLOR)


def map_extent(points, length_scale) -> tuple:
    """The in-plane square of the report's maps: the x-y box of the characteristic points, enlarged
    by 20 % on each side (at least +-0.3 length scales around them when they coincide in x-y)."""
    P = np.array([p for _, p in points], dtype=float)
    lo, hi = P[:, :2].min(axis=0), P[:, :2].max(axis=0)
    c, half = 0.5 * (lo + hi), 0.5 * float((hi - lo).max())
    half = 1.2 * half if half > 0 else 0.3 * float(length_scale)
    return (c[0] - half, c[0] + half, c[1] - half, c[1] + half)


def _map_stats_html(maps, names) -> str:
    """Min, mean and max of the indices ``names`` over each map, and the maps' point counts."""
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
        limits = (f", {c['out of limits']} out of joint limits" if "out of limits" in c else "")
        counts.append(f"{'AB'[i] + ': ' if two else ''}{len(m)} points, {c['ok']} valid, "
                      f"{c['unreachable']} unreachable{limits}, {c['singular']} singular")
    return "\n".join(rows) + f'<p class="muted">{_e("; ".join(counts))}.</p>'


def _maps_html(analyses, options) -> str:
    """Workspace colour maps on the plane z = z(Q0), compliance ellipsoids at the points and, for
    two robots, side-by-side comparisons on one colour scale (:mod:`pkmstiff.maps`,
    :mod:`pkmstiff.plots`). The maps are kept in each analysis's ``maps["plane"]``."""
    from ..maps import plane_grid, stiffness_map

    pts = [(p.label, p.position) for p in analyses[0].points]
    robots = [ra.robot for ra in analyses]
    z0 = float(pts[0][1][2])
    extent = map_extent(pts, max(r.length_scale for r in robots))
    n = options.get("map_n", 31)
    plane = f"z={z0!r}"
    L = _units(robots[0])[0]
    rot = _e(_rotation_text(analyses[0].rotation))
    parts = [f"<h3>Workspace maps on the plane z = {z0:g} {_e(L)}</h3>",
             f'<p class="muted">{n} &times; {n} grid, x {extent[0]:.4g} to {extent[1]:.4g}, '
             f"y {extent[2]:.4g} to {extent[3]:.4g} {_e(L)}, platform {rot}. Grey: unreachable "
             "(the black line is the workspace boundary); red crosses: singular postures. "
             "<code>c_tran_max</code>: largest deflection per unit force (largest eigenvalue of "
             "k<sub>tran</sub>); <code>c_rot_max</code>: largest rotation per unit moment.</p>"]
    try:
        grid = plane_grid(plane, extent, n)
        maps = [stiffness_map(r, grid, rotation=analyses[0].rotation, matrices=("compliance",))
                for r in robots]
    except PkmstiffError as exc:
        return parts[0] + f'<p class="note">Maps not computed: {_e(exc)}</p>'
    for ra, m in zip(analyses, maps):
        ra.maps["plane"] = m
    if any(m.out_of_limits is not None and (m.evaluated & m.out_of_limits).any() for m in maps):
        parts[1] = parts[1].replace(
            "; red crosses", f"; {OUT_OF_LIMITS_COLOR_NAME}: out of the joint limits "
            "(reached with a joint outside its limits: not valid, no value, "
            "counted apart below); red crosses")
    parts += _map_figures_html(maps, robots)
    parts.append(_map_stats_html(maps, MAP_STATISTICS))
    # ellipsoids at the characteristic points
    parts.append("<h3>Compliance ellipsoids at the characteristic points</h3>")
    parts.extend(_ellipsoids_html(analyses))
    return "\n".join(parts)


def _rotation_text(rot) -> str:
    """A platform orientation as the page words it: ``rotation 0`` or ``rotation (..) rad``."""
    return ("rotation 0" if not np.any(rot)
            else f"rotation ({', '.join(f'{v:.6g}' for v in rot)}) rad")


def _map_figures_html(maps, robots) -> list:
    """The colour maps of :data:`MAP_FIGURES` as HTML parts: one robot's side by side, two robots'
    compared (A, B and A/B) one index a row; a note for figures that could not be drawn."""
    from ..plots import plot_compare, plot_plane

    parts, figs = [], []
    names = MAP_FIGURES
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
    return parts


def _ellipsoid_scale(analyses):
    """One magnification for all robots, so that the ellipsoids compare at a glance: the largest
    semi-axis drawn is 40 % of the smallest distance between the points (None when no compliance
    is positive). Returns (the (k, 3) non-singular points of each robot, the magnification)."""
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
    return P_all, scale


def _ellipsoids_html(analyses) -> list:
    """The translational compliance ellipsoids at the points, one 3-D panel per robot on the same
    axes (HTML parts; none when no point is non-singular, a note when they cannot be drawn)."""
    from ..plots import plot_ellipsoids

    L, F = _units(analyses[0].robot)
    ell = []
    P_all, scale = _ellipsoid_scale(analyses)
    drawn = [(i, ra, P) for i, (ra, P) in enumerate(zip(analyses, P_all)) if len(P)]
    if drawn:
        fig = _new_figure(6.4 * len(drawn), 5.4)
        axes = [fig.add_subplot(1, len(drawn), k + 1, projection="3d") for k in range(len(drawn))]
        try:
            for ax, (i, ra, P) in zip(axes, drawn):
                tag = f"{'AB'[i]}: " if len(analyses) == 2 else ""
                plot_ellipsoids(ra.robot, P, rotation=ra.rotation, scale=scale, ax=ax,
                                title=f"{tag}{ra.robot.name}\ntranslational compliance ellipsoids")
            lims = [np.array([ax.get_xlim3d(), ax.get_ylim3d(), ax.get_zlim3d()]) for ax in axes]
            lo = np.min([lim[:, 0] for lim in lims], axis=0)
            hi = np.max([lim[:, 1] for lim in lims], axis=0)
            for ax in axes:  # the same box for both robots
                ax.set_xlim3d(lo[0], hi[0])
                ax.set_ylim3d(lo[1], hi[1])
                ax.set_zlim3d(lo[2], hi[2])
                ax.set_box_aspect(hi - lo)
            ell.append(_figure_html(
                fig, "Deflection of the tool point under all unit forces (moments zero) at "
                + ", ".join(p.label for p in analyses[0].points if p.ok)
                + f" ({L} per {F}), magnified {scale:.3g} times"
                + (", the same magnification and axes for both robots" if len(drawn) == 2 else "")
                + "; coloured by c_tran_max", "fig-ellipsoids"))
        except PkmstiffError as exc:
            _close(fig)
            ell.append(f'<p class="note">Ellipsoids not drawn: {_e(exc)}</p>')
    return ell
