"""Plots of stiffness maps (matplotlib, an optional dependency: ``pip install 'pkmstiff[plot]'``).

matplotlib is imported through :func:`pkmstiff._util.optional.require`: without it every function
raises :class:`~pkmstiff.errors.MissingDependencyError` (a :class:`PkmstiffError`) naming the extra
``plot``.

Every function draws on a new :class:`matplotlib.figure.Figure` (no pyplot, so no GUI backend is
touched and nothing global changes; files are rendered by the Agg/SVG/PDF canvases), or on the
axes passed as ``ax``, returns the Figure, and saves it when ``path`` is given (format from the
suffix: ``.png``, ``.svg``, ``.pdf``).

* :func:`plot_plane` -- colour map of an index on a plane, with the workspace boundary (outline of
  the reachable region), unreachable points grey, points out of the joint limits in their own
  colour (:data:`OUT_OF_LIMITS_COLOR`) and singular points marked;
* :func:`plot_scatter3d` -- 3D scatter of an index over a box or a point cloud;
* :func:`plot_ellipsoids` -- translational compliance ellipsoids at chosen points;
* :func:`plot_compare` -- two maps side by side on one colour scale, with their ratio;
* :func:`draw_robot` -- a robot's chains in 3D at a posture: links, joints by kind, springs, their
  frames, the tool point and the world axes (:func:`robot_geometry`: what it draws, as data).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ._util.checks import finite_array, finite_float, positive_float, positive_int
from ._util.optional import require
from .errors import InputError, PkmstiffError

__all__ = ["plot_plane", "plot_scatter3d", "plot_ellipsoids", "plot_compare", "ellipsoid_surface",
           "plot_compensation", "draw_robot", "robot_geometry", "ChainDrawing", "JointMark", "require_matplotlib"]


#: the colour of points out of the joint limits (``StiffnessMap.out_of_limits``) in plane and 3D
#: plots: apart from the grey of unreachable points and the red of singular ones
OUT_OF_LIMITS_COLOR = "#e66101"
#: the legend label of those points
OUT_OF_LIMITS_LABEL = "out of joint limits"
#: that colour in words, for captions (the HTML report's)
OUT_OF_LIMITS_COLOR_NAME = "orange"


def _out_of_limits(smap) -> np.ndarray:
    """(N,) bool: the map's evaluated points out of the joint limits (all False for a map of a
    robot without limits, whose ``out_of_limits`` is None)."""
    if smap.out_of_limits is None:
        return np.zeros(len(smap.points), dtype=bool)
    return smap.evaluated & np.asarray(smap.out_of_limits, dtype=bool)


def require_matplotlib():
    """Import and return matplotlib (with :mod:`matplotlib.figure`, the Figure class every plot
    uses), or raise :class:`~pkmstiff.errors.MissingDependencyError` (extra ``plot``) saying how
    to install it."""
    matplotlib = require("matplotlib", "plot", "plotting")
    require("matplotlib.figure", "plot", "plotting", package="matplotlib")
    return matplotlib


def _figure(ax, figsize, projection=None):
    require_matplotlib()
    from matplotlib.figure import Figure

    if ax is not None:
        return ax.figure, ax
    fig = Figure(figsize=figsize, layout="constrained")
    return fig, fig.add_subplot(projection=projection)


def _finish(fig, path, dpi):
    if path is not None:
        path = Path(path)
        if path.suffix.lower() not in (".png", ".svg", ".pdf"):
            raise InputError(f"{path}: plots are saved as .png, .svg or .pdf", argument="path")
        fig.savefig(path, dpi=dpi)
    return fig


def _label(smap, name):
    return f"{name} [{smap.unit(name)}]"


def _norm(values, log, vmin=None, vmax=None):
    """A colour normalization for the finite values; log=None picks log for a positive range
    spanning more than a factor 30."""
    from matplotlib.colors import LogNorm, Normalize

    v = np.asarray(values, dtype=float)
    v = v[np.isfinite(v)]
    lo = float(v.min()) if vmin is None and v.size else vmin
    hi = float(v.max()) if vmax is None and v.size else vmax
    if lo is None or hi is None:
        lo, hi = 0.0, 1.0
    if log is None:
        log = lo > 0 and hi / lo > 30
    if log:
        if lo is not None and lo <= 0:
            raise InputError("a log colour scale needs positive values; pass log=False",
                             argument="log")
        return LogNorm(vmin=lo, vmax=hi if hi > lo else lo * 10)
    return Normalize(vmin=lo, vmax=hi if hi > lo else lo + 1)


def _plane_of(smap, plane):
    if smap.kind == "plane" and plane is None:
        return smap
    if smap.kind in ("box", "plane"):
        return smap.slice_plane(plane)
    raise PkmstiffError("a plane plot needs a plane or box grid; for scattered points use "
                        "plot_scatter3d")


def _mark_out_of_limits(ax, A, B, ool):
    """Fill the grid cells where ``ool`` (A's shape) is True with :data:`OUT_OF_LIMITS_COLOR`, over
    the background (no index value there to hide); returns the legend handle."""
    from matplotlib.colors import ListedColormap
    from matplotlib.patches import Patch

    ax.pcolormesh(A, B, np.ma.MaskedArray(np.ones(ool.shape), ~ool),
                  cmap=ListedColormap([OUT_OF_LIMITS_COLOR]), shading="nearest")
    return Patch(facecolor=OUT_OF_LIMITS_COLOR, edgecolor="none", label=OUT_OF_LIMITS_LABEL)


def _draw_plane(ax, pm, name, norm, cmap, boundary, mark_singular, colorbar=True):
    from matplotlib.lines import Line2D
    from matplotlib.patches import Patch

    A, B = np.meshgrid(pm.axes[0], pm.axes[1], indexing="ij")
    values = pm.grid(name)
    ax.set_facecolor("#d9d9d9")  # unreachable / undefined points show the background
    mesh = ax.pcolormesh(A, B, values, norm=norm, cmap=cmap, shading="nearest")
    handles = []
    ool = _out_of_limits(pm)
    if (~pm.valid_mask(name) & ~ool).any():
        handles.append(Patch(facecolor="#d9d9d9", edgecolor="none", label="unreachable / undefined"))
    if ool.any():
        handles.append(_mark_out_of_limits(ax, A, B, ool.reshape(pm.shape)))
    reach = (pm.evaluated & pm.reachable).reshape(pm.shape)
    if boundary and reach.any() and not reach.all() and min(pm.shape) > 1:
        ax.contour(A, B, reach.astype(float), levels=[0.5], colors="k", linewidths=1.2)
        handles.append(Line2D([], [], color="k", lw=1.2, label="workspace boundary"))
    sing = (pm.evaluated & pm.reachable & pm.singular).reshape(pm.shape)
    if mark_singular and sing.any():
        ax.plot(A[sing], B[sing], "rx", ms=5)
        handles.append(Line2D([], [], color="r", marker="x", ls="none", label="singular"))
    L = pm.units.get("length", "")
    ax.set_xlabel(f"{pm.axis_names[0]} [{L}]")
    ax.set_ylabel(f"{pm.axis_names[1]} [{L}]")
    ax.set_aspect("equal")
    if handles:
        ax.legend(handles=handles, loc="upper center", bbox_to_anchor=(0.5, -0.13),
                  ncol=len(handles), fontsize="x-small", frameon=False)
    if colorbar:
        ax.figure.colorbar(mesh, ax=ax, label=_label(pm, name), shrink=0.9)
    return mesh


def plot_plane(smap, index: str = "c_tran_max", *, plane=None, ax=None, log=None,
               cmap: str = "viridis", vmin=None, vmax=None, boundary: bool = True,
               mark_singular: bool = True, title: str | None = None, path=None, dpi: int = 120):
    """Colour map of one index on a plane.

    Parameters
    ----------
    smap : StiffnessMap on a plane grid, or on a box grid (then ``plane`` picks the layer, e.g.
        ``"z=0"``; default the middle layer normal to z).
    index : index name (:data:`pkmstiff.maps.INDEX_INFO`).
    log : None (automatic: log scale for positive values spanning more than 30x), True or False.
    boundary : draw the outline of the reachable region (a contour of the reachable mask, so it lies
        between grid points, within one grid step of the true boundary).
    mark_singular : mark singular points with red crosses.
    path : optional file to save (.png, .svg, .pdf).

    Points out of the joint limits (a map of a robot with ``limits``: ``smap.out_of_limits``)
    are filled with :data:`OUT_OF_LIMITS_COLOR`, with their own legend entry, apart from the
    grey of the unreachable points.

    Returns
    -------
    matplotlib.figure.Figure
    """
    pm = _plane_of(smap, plane)
    fig, ax = _figure(ax, (6.4, 5.2))
    values = pm.index(index)[pm.valid_mask(index)]
    _draw_plane(ax, pm, index, _norm(values, log, vmin, vmax), cmap, boundary, mark_singular)
    ax.set_title(title if title is not None else
                 f"{pm.robot_name}\n{index} on {pm.plane[0]} = {pm.plane[1]:g} {pm.units['length']}",
                 fontsize="medium")
    return _finish(fig, path, dpi)


def plot_scatter3d(smap, index: str = "c_tran_max", *, ax=None, log=None, cmap: str = "viridis",
                   vmin=None, vmax=None, above=None, below=None, show_invalid: bool = True,
                   max_points: int = 20000, size: float = 8.0, title: str | None = None, path=None,
                   dpi: int = 120):
    """3D scatter of an index at the map's valid points.

    ``above`` / ``below`` keep only points whose value is above / below a level (the region
    beyond an iso-surface of the index). At most ``max_points`` points are drawn (an even
    subsample, same every time); ``show_invalid`` adds unreachable and singular points as small
    grey and red dots, and points out of the joint limits (a map of a robot with limits) as
    :data:`OUT_OF_LIMITS_COLOR` triangles.
    """
    max_points = positive_int(max_points, "max_points")
    size = positive_float(size, "size")
    above = None if above is None else finite_float(above, "above")
    below = None if below is None else finite_float(below, "below")
    fig, ax = _figure(ax, (6.8, 5.6), projection="3d")
    v = smap.index(index).astype(float)
    m = smap.valid_mask(index)
    if above is not None:
        m &= v > above
    if below is not None:
        m &= v < below
    idx = np.nonzero(m)[0]
    step = max(1, int(np.ceil(len(idx) / max_points))) if len(idx) else 1
    idx = idx[::step]
    norm = _norm(v[smap.valid_mask(index)], log, vmin, vmax)
    p = smap.points
    sc = ax.scatter(p[idx, 0], p[idx, 1], p[idx, 2], c=v[idx], norm=norm, cmap=cmap, s=size,
                    depthshade=False)
    if show_invalid:
        ool = _out_of_limits(smap)
        bad = np.nonzero(smap.evaluated & ~smap.reachable & ~ool)[0]
        bad = bad[::max(1, int(np.ceil(len(bad) / max_points)))] if len(bad) else bad
        if len(bad):
            ax.scatter(p[bad, 0], p[bad, 1], p[bad, 2], c="0.75", s=1.0, alpha=0.3,
                       label="unreachable")
        out = np.nonzero(ool)[0]
        out = out[::max(1, int(np.ceil(len(out) / max_points)))] if len(out) else out
        if len(out):
            ax.scatter(p[out, 0], p[out, 1], p[out, 2], c=OUT_OF_LIMITS_COLOR, marker="^",
                       s=4.0, alpha=0.6, label=OUT_OF_LIMITS_LABEL)
        sing = np.nonzero(smap.evaluated & smap.reachable & smap.singular)[0]
        if len(sing):
            ax.scatter(p[sing, 0], p[sing, 1], p[sing, 2], c="r", s=6.0, label="singular")
        if len(bad) or len(out) or len(sing):
            ax.legend(loc="upper left", fontsize="x-small")
    L = smap.units.get("length", "")
    ax.set_xlabel(f"x [{L}]")
    ax.set_ylabel(f"y [{L}]")
    ax.set_zlabel(f"z [{L}]")
    _equal_3d(ax, p[smap.evaluated] if smap.evaluated.any() else p)
    fig.colorbar(sc, ax=ax, label=_label(smap, index), shrink=0.7, pad=0.1)
    level = ("" if above is None else f", > {above:g}") + ("" if below is None else f", < {below:g}")
    ax.set_title(title if title is not None else f"{smap.robot_name}\n{index}{level}",
                 fontsize="medium")
    return _finish(fig, path, dpi)


def _equal_3d(ax, pts):
    lo, hi = pts.min(axis=0), pts.max(axis=0)
    span = np.where(hi - lo > 0, hi - lo, 1.0)
    ax.set_xlim(lo[0], lo[0] + span[0])
    ax.set_ylim(lo[1], lo[1] + span[1])
    ax.set_zlim(lo[2], lo[2] + span[2])
    ax.set_box_aspect(span)


def _ellipsoid_targets(smap, points, max_count):
    valid = smap.valid & np.isfinite(smap.matrices["compliance"]).all(axis=(1, 2))
    if points is None:
        idx = np.nonzero(valid)[0]
        if len(idx) == 0:
            raise PkmstiffError("the map has no valid point for an ellipsoid")
        return idx[np.unique(np.linspace(0, len(idx) - 1, min(max_count, len(idx))).round()
                             .astype(int))]
    pts = np.asarray(points)
    if pts.dtype.kind in "iu" and pts.ndim == 1:
        idx = pts
        if np.any(~valid[idx]):
            raise PkmstiffError("ellipsoids need valid map points; points "
                                f"{idx[~valid[idx]].tolist()} are unreachable or singular")
        return idx
    pts = np.atleast_2d(finite_array(points, "points", last=(3,)))
    d = np.linalg.norm(smap.points[None, :, :] - pts[:, None, :], axis=2)
    d[:, ~valid] = np.inf
    if not np.isfinite(d).any():
        raise PkmstiffError("the map has no valid point for an ellipsoid")
    return np.argmin(d, axis=1)


def ellipsoid_surface(C, centre, scale: float = 1.0, resolution: int = 24) -> np.ndarray:
    """Points p + scale * C u for unit vectors u on a (resolution // 2, resolution) latitude-
    longitude grid: the surface of the deflection ellipsoid of a 3x3 compliance C (symmetric) at
    p, shape (resolution // 2, resolution, 3)."""
    resolution = positive_int(resolution, "resolution", minimum=2)
    scale = finite_float(scale, "scale")
    u, t = np.meshgrid(np.linspace(0, 2 * np.pi, resolution), np.linspace(0, np.pi, resolution // 2))
    sphere = np.stack([np.cos(u) * np.sin(t), np.sin(u) * np.sin(t), np.cos(t)], axis=-1)
    return np.asarray(centre, dtype=float) + scale * (sphere @ np.asarray(C, dtype=float).T)


def plot_ellipsoids(source, points=None, *, rotation=None, scale=None, max_count: int = 27,
                    normalize: bool = False, color_by: str = "c_tran_max", cmap: str = "viridis",
                    ax=None, resolution: int = 24,
                    title: str | None = None, path=None, dpi: int = 120):
    """Translational compliance ellipsoids: at a point p, the tool-point deflections C_tt f under all
    unit forces f (moments zero), drawn magnified around p. Its semi-axes are the eigenvectors of
    the translational compliance block C[:3, :3] with lengths the eigenvalues (length per force).

    Parameters
    ----------
    source : StiffnessMap with the ``compliance`` matrix kept, or a Robot (then the compliance is
        computed at ``points`` with ``rotation``).
    points : positions (k, 3) (the nearest valid map points are used), flat map indices (int
        array), or None (up to ``max_count`` valid points spread over the map).
    scale : magnification (length drawn per length of deflection under a unit force); default so
        that the largest semi-axis is 40 % of the smallest distance between the drawn points.
    normalize : draw every ellipsoid with the same largest semi-axis (shapes and directions only;
        the colour still tells the size), for maps whose compliance varies by orders of magnitude.
    color_by : index used to colour the ellipsoids.
    """
    from .maps import StiffnessMap, stiffness_map

    max_count = positive_int(max_count, "max_count")
    scale = None if scale is None else positive_float(scale, "scale")
    if isinstance(source, StiffnessMap):
        smap = source
        if "compliance" not in smap.matrices:
            raise PkmstiffError("this map kept no compliance matrices; build it with "
                                "matrices=('compliance', ...) to draw ellipsoids")
    else:
        if points is None:
            raise InputError("give the points at which to draw ellipsoids", argument="points")
        smap = stiffness_map(source, np.atleast_2d(finite_array(points, "points", last=(3,))),
                             rotation=rotation, matrices=("compliance",))
        points = None
    idx = _ellipsoid_targets(smap, points, max_count)
    C = smap.matrices["compliance"][idx, :3, :3].astype(float)
    centres = smap.points[idx]
    w, v = np.linalg.eigh(0.5 * (C + np.swapaxes(C, 1, 2)))
    if scale is None:
        if len(centres) > 1:
            d = np.linalg.norm(centres[:, None] - centres[None], axis=2)
            d[d == 0] = np.inf
            spacing = float(d.min())
        else:
            spacing = 1.0
        scale = 0.4 * spacing / (1.0 if normalize else float(np.abs(w).max()))
    if normalize:
        C = C / np.abs(w).max(axis=1)[:, None, None]
        w = w / np.abs(w).max(axis=1, keepdims=True)
    fig, ax = _figure(ax, (6.8, 5.6), projection="3d")
    from matplotlib import colormaps

    cvals = smap.index(color_by)[idx].astype(float)
    norm = _norm(cvals, None)
    colours = colormaps[cmap](norm(cvals))
    for k in range(len(idx)):
        X = ellipsoid_surface(C[k], centres[k], scale, resolution)
        ax.plot_surface(X[..., 0], X[..., 1], X[..., 2], color=colours[k], linewidth=0,
                        antialiased=True, shade=True, alpha=0.9)
    from matplotlib.cm import ScalarMappable

    fig.colorbar(ScalarMappable(norm=norm, cmap=cmap), ax=ax, label=_label(smap, color_by),
                 shrink=0.7, pad=0.1)
    L, F = smap.units.get("length", ""), smap.units.get("force", "")
    ax.set_xlabel(f"x [{L}]")
    ax.set_ylabel(f"y [{L}]")
    ax.set_zlabel(f"z [{L}]")
    reach = float(np.abs(w).max()) * scale
    _equal_3d(ax, np.concatenate([centres - reach, centres + reach]))
    ax.set_title(title if title is not None else
                 f"{smap.robot_name}\ntranslational compliance ellipsoids "
                 + ("(normalized shapes)" if normalize else
                    f"(deflection under a unit force [{F}], magnified {scale:.3g}x)"),
                 fontsize="medium")
    return _finish(fig, path, dpi)


def _times(r: float) -> str:
    """A ratio as text: 9.87x, 123x, 5,240x, 1.2e+07x."""
    if not np.isfinite(r):
        return "-"
    if abs(r) >= 1e6 or abs(r) < 1e-3:
        return f"{r:.3g}x"
    if abs(r) >= 1000:
        return f"{r:,.0f}x"
    return f"{r:.3g}x"


def plot_compare(map_a, map_b, index: str = "c_rx", *, plane=None, log=None, cmap: str = "viridis",
                 labels=None, ratio: bool = True, title: str | None = None, path=None,
                 dpi: int = 120):
    """Two maps of the same points side by side on one colour scale, and their ratio A / B.

    Both panels share the normalization (log scale by default when the values span more than 30x),
    so a difference in level is visible at a glance; the third panel (``ratio=True``) maps the
    pointwise ratio A / B and the title gives its median and range over the points valid in both.
    Points out of the joint limits (in either map, for a robot with ``limits``) have no ratio: the
    ratio panel fills them with :data:`OUT_OF_LIMITS_COLOR`, with their own legend entry, as the
    two maps' panels do.

    Parameters
    ----------
    map_a, map_b : StiffnessMap over the same plane (or box: ``plane`` picks the layer).
    labels : two names (default the robot names).
    """
    from .maps import index_ratio

    pa, pb = _plane_of(map_a, plane), _plane_of(map_b, plane)
    if not np.array_equal(pa.points, pb.points):
        raise PkmstiffError("the two maps are not over the same points")
    require_matplotlib()
    from matplotlib.figure import Figure

    labels = labels or (pa.robot_name, pb.robot_name)
    values = np.concatenate([pa.index(index)[pa.valid_mask(index)],
                             pb.index(index)[pb.valid_mask(index)]])
    norm = _norm(values, log)
    n = 3 if ratio else 2
    fig = Figure(figsize=(4.6 * n + 0.8, 4.8), layout="constrained")
    axes = fig.subplots(1, n)
    mesh = None
    for ax, pm, lab in zip(axes, (pa, pb), labels):
        mesh = _draw_plane(ax, pm, index, norm, cmap, True, True, colorbar=False)
        ax.set_title(lab, fontsize="medium")
    fig.colorbar(mesh, ax=list(axes[:2]), label=_label(pa, index), shrink=0.9)
    r = index_ratio(pa, pb, index)
    ok = np.isfinite(r)
    n_ool = int((_out_of_limits(pa) | _out_of_limits(pb)).sum())
    apart = f"; {n_ool} out of joint limits, not compared" if n_ool else ""
    if ok.any():
        med, lo, hi = float(np.median(r[ok])), float(r[ok].min()), float(r[ok].max())
        text = (f"{index} ratio A/B: median {_times(med)} (range {_times(lo)} to {_times(hi)}, "
                f"{int(ok.sum())} points{apart})")
    else:
        text = f"{index}: no point valid in both maps{apart}"
    if ratio:
        ax = axes[2]
        A, B = np.meshgrid(pa.axes[0], pa.axes[1], indexing="ij")
        ax.set_facecolor("#d9d9d9")
        rnorm = _norm(r[ok], None) if ok.any() else None
        rm = ax.pcolormesh(A, B, np.ma.MaskedArray(r, ~ok).reshape(pa.shape), norm=rnorm,
                           cmap="magma", shading="nearest")
        # out of the joint limits in either map: never a ratio, their own colour and legend entry
        ool = (_out_of_limits(pa) | _out_of_limits(pb)).reshape(pa.shape)
        if ool.any():
            ax.legend(handles=[_mark_out_of_limits(ax, A, B, ool)], loc="upper center",
                      bbox_to_anchor=(0.5, -0.13), fontsize="x-small", frameon=False)
        reach = (pa.evaluated & pa.reachable).reshape(pa.shape)
        if reach.any() and not reach.all() and min(pa.shape) > 1:
            ax.contour(A, B, reach.astype(float), levels=[0.5], colors="k", linewidths=1.2)
        if ok.any():
            ax.text(0.03, 0.03, f"median {_times(med)}", transform=ax.transAxes, fontsize="small",
                    bbox=dict(facecolor="white", alpha=0.85, edgecolor="none"))
        L = pa.units.get("length", "")
        ax.set_xlabel(f"{pa.axis_names[0]} [{L}]")
        ax.set_ylabel(f"{pa.axis_names[1]} [{L}]")
        ax.set_aspect("equal")
        ax.set_title("ratio A / B", fontsize="medium")
        fig.colorbar(rm, ax=ax, label=f"{index} A / B", shrink=0.9)
    plane_txt = f"{pa.plane[0]} = {pa.plane[1]:g} {pa.units['length']}"
    fig.suptitle(title if title is not None else
                 f"A: {labels[0]}   B: {labels[1]}   on {plane_txt}\n{text}", fontsize="medium")
    return _finish(fig, path, dpi)


# -- the drawing of a robot at a posture ---------------------------------------------------------
#: how each kind of joint is drawn: (marker, face colour, edge colour, legend label)
JOINT_STYLE = {
    "passive": ("o", "white", "k", "passive joint"),
    "actuated": ("s", "#d62728", "k", "actuated joint (and its spring)"),
    "spring": ("D", "#ff7f0e", "k", "spring (6-dof, 1-dof, link)"),
}
#: marker sizes (points), drawn in JOINT_STYLE's order: where joints share a place (a U joint
#: at the end of a prismatic leg, a beam's spring at a joint) each shows around the next
_MARKER_SIZE = {"passive": 14, "actuated": 9, "spring": 6}
#: the chains' link colours, in the file's order (cycled; no red, green or blue: the frames')
_CHAIN_COLOURS = ("#9467bd", "#8c564b", "#17becf", "#bcbd22", "#e377c2", "#7f7f7f", "#1a1a1a",
                  "#c49c94")
#: the frames' axes x, y, z
_AXIS_COLOURS = ("#e41a1c", "#4daf4a", "#377eb8")


@dataclass(frozen=True)
class JointMark:
    """One joint of a drawing: an element of a chain at one place (a U joint's two axes are one
    mark; a link in several segments has one mark per segment's spring).

    kind : ``"actuated"``, ``"passive"`` or ``"spring"`` (the element's variables: an actuated
        one, else a passive one, else springs only).
    label : the element's label (``"J2"``, ``"passive rzry"``, ``"foot"``).
    position : (3,) origin of the frame its last op leaves (world frame, length unit): a
        prismatic joint's mark is at the end of its stroke.
    rotation : (3, 3) that frame's axes as columns (world frame).
    """

    kind: str
    label: str
    position: np.ndarray
    rotation: np.ndarray


@dataclass(frozen=True)
class ChainDrawing:
    """One chain at a posture, as drawn.

    name : the chain's name.
    path : (m, 3) the polyline base -> tool point through every op frame (world frame, length
        unit): links (constant transforms) and prismatic strokes.
    base : (3,) the chain's base point (where its first op acts).
    joints : tuple of JointMark, in chain order.
    strokes : (s, 2, 3) the travel of its prismatic actuated and passive joints: from where the
        op acts to where it leaves (zero strokes left out).
    """

    name: str
    path: np.ndarray
    base: np.ndarray
    joints: tuple
    strokes: np.ndarray


def plot_compensation(result, *, path=None, dpi: int = 120, title: str | None = None):
    """The deflection along a path before and after compensation
    (:class:`pkmstiff.compensation.CompensationResult`): the translational deflection |dp| of the
    uncompensated targets and the residual |dp| at the compensated inputs (length unit, log scale)
    over the row index, with the rotational ones (rad) in a second panel; rows that were not
    compensated (:attr:`~pkmstiff.compensation.CompensationResult.status` not 0) are marked.

    Returns the matplotlib Figure (saved to ``path`` if given: .png, .svg or .pdf)."""
    from .compensation import STATUS

    require_matplotlib()
    from matplotlib.figure import Figure

    fig = Figure(figsize=(7.5, 5.2), layout="constrained")
    ax, ax2 = fig.subplots(2, 1, sharex=True)
    rows = np.arange(len(result.status))
    ok = result.status == 0
    for a, part, unit in ((ax, slice(0, 3), "length unit"), (ax2, slice(3, 6), "rad")):
        before = np.linalg.norm(result.deflection[:, part], axis=1)
        after = np.linalg.norm(result.residual[:, part], axis=1)
        a.semilogy(rows, np.where(before > 0, before, np.nan), color="#b2182b", lw=1.4,
                   label="before (uncompensated)", gid="before")
        a.semilogy(rows[ok], np.where(after[ok] > 0, after[ok], np.nan), color="#2166ac", lw=1.4,
                   label="after compensation", gid="after")
        shown = before[before > 0]
        top = float(shown.max()) if shown.size else 1.0   # flagged rows: marked at the top
        for code in (1, 2, 3):
            bad = rows[result.status == code]
            if bad.size:
                a.plot(bad, np.full(bad.size, top), "x", ms=6, label=STATUS[code],
                       gid=f"status {code}")
        a.set_ylabel(f"|{'translation' if unit != 'rad' else 'rotation'}| [{unit}]")
        a.grid(True, which="both", alpha=0.3)
    ax2.set_xlabel("path row")
    ax.legend(fontsize=8, loc="best")
    n = int(ok.sum())
    ax.set_title(title or f"deflection along the path: {n} of {len(rows)} rows compensated "
                 f"(tolerance {result.tol:g} of the deflection)", fontsize=9)
    return _finish(fig, path, dpi)


def robot_geometry(robot, posture, index: int = 0) -> tuple:
    """Every chain of ``robot`` at posture ``index`` of ``posture``, as :func:`draw_robot` draws it.

    Parameters
    ----------
    robot : Robot
    posture : Posture of ``robot`` (:meth:`Robot.posture`), a single pose or a batch.
    index : flat index of the pose in a batch (0 <= index < N).

    Returns
    -------
    tuple of ChainDrawing, in the file's order (positions in the world frame, length unit).
    """
    from .kinematics import op_frames
    from .posture import require_posture

    require_posture(robot, posture)
    N = len(posture.position)
    if not isinstance(index, (int, np.integer)) or isinstance(index, (bool, np.bool_)) \
            or not 0 <= index < N:
        raise InputError(f"index must be a flat posture index from 0 to {N - 1}, got {index!r}",
                         argument="index")
    if not bool(np.asarray(posture.reachable)[index]):
        raise PkmstiffError(f"posture {index} is unreachable (posture.reachable is False): "
                            "nothing to draw")
    out = []
    for chain, x in zip(robot.chains, posture.variables):
        R, P = op_frames(chain, x[index])
        out.append(_chain_drawing(chain, R[0], P[0], robot.length_scale))
    return tuple(out)


def _chain_drawing(chain, R, P, length_scale) -> ChainDrawing:
    """The drawing of one chain from its op frames R (n_ops, 3, 3), P (n_ops, 3)."""
    C = chain.constants
    base = C[0, :3, 3].copy()
    before = [base] + [P[k - 1] + R[k - 1] @ C[k, :3, 3] for k in range(1, chain.n_ops)]
    tool = (P[-1] + R[-1] @ C[-1, :3, 3]) if chain.n_ops else base   # no op: C_0 is all
    points = [base]
    for k in range(chain.n_ops):
        points += [before[k], P[k]]
    points.append(tool)
    path = np.array(points)
    tiny = 1e-12 * length_scale
    keep = np.r_[True, np.linalg.norm(np.diff(path, axis=0), axis=1) > tiny]
    moving = {i for i, v in enumerate(chain.variables) if v.role in ("actuated", "passive")}
    strokes = [(before[k], P[k]) for k in range(chain.n_ops)
               if chain.op_axes[k] < 3 and np.linalg.norm(P[k] - before[k]) > tiny
               and moving & set(np.nonzero(chain.incidence[k])[0].tolist())]
    return ChainDrawing(chain.name, path[keep], base, _joint_marks(chain, R, P, length_scale),
                        np.array(strokes, dtype=float).reshape(-1, 2, 3))


def _joint_marks(chain, R, P, length_scale) -> tuple:
    """One :class:`JointMark` per element with variables and per place its ops leave."""
    roles = [v.role for v in chain.variables]
    marks = []
    for element in chain.elements:
        if not element.variables:
            continue
        own = sorted(set(element.variables))
        ops = np.nonzero(np.any(chain.incidence[:, own] != 0, axis=1))[0]
        kinds = {roles[v] for v in own}
        kind = "actuated" if "actuated" in kinds else "passive" if "passive" in kinds else "spring"
        groups = []
        for k in ops:                     # consecutive ops at one place make one mark
            if groups and np.linalg.norm(P[k] - P[groups[-1][-1]]) <= 1e-9 * length_scale:
                groups[-1].append(k)
            else:
                groups.append([k])
        for g in groups:
            marks.append(JointMark(kind, element.label, P[g[-1]].copy(), R[g[-1]].copy()))
    return tuple(marks)


def draw_robot(robot, posture, ax=None, *, index: int = 0, frames: bool = True,
               frame_size: float | None = None, labels: bool = False, legend: bool = True,
               title: str | None = None, path=None, dpi: int = 120):
    """A 3D drawing of every chain at a posture, to check a model at a glance.

    Each chain is drawn in its colour as the polyline of its links from its base (a triangle)
    to the tool point, through the frame of every elementary op (the chain's forward
    kinematics, :func:`pkmstiff.kinematics.op_frames`), the travel of its prismatic joints as a
    wide pale band; its joints are marked by kind (:data:`JOINT_STYLE`: passive, actuated,
    springs), each with its frame (x, y, z axes in red, green, blue); the tool point at the
    posture is a star and the world axes are drawn at the origin. The axes have equal scales.

    Parameters
    ----------
    robot : Robot
    posture : Posture of ``robot`` (:meth:`Robot.posture`).
    ax : a 3D matplotlib Axes to draw on, or None for a new figure.
    index : flat index of the pose in a batch posture.
    frames : draw the joint frames.
    frame_size : length of a joint frame's axes (length unit); default 8 % of the drawing's
        extent; the world axes are twice as long.
    labels : write each joint's label (its element's ``name``) beside it.
    legend : add the legend (one entry per chain and per kind of joint drawn).
    title : default: the robot's name and the pose (position in the length unit, rotation
        vector in rad).
    path : save the figure there (``.png``, ``.svg``, ``.pdf``).

    Returns
    -------
    matplotlib.figure.Figure
        Artists carry ``gid`` s: ``"<chain>/links"``, ``"<chain>/<kind>"`` (one marker line per
        kind), ``"<chain>/strokes"``, ``"<chain>/base"``, ``"<chain>/frames"``, ``"tool"``,
        ``"world"``.
    """
    chains = robot_geometry(robot, posture, index)
    frame_size = None if frame_size is None else positive_float(frame_size, "frame_size")
    if ax is not None and getattr(ax, "name", None) != "3d":
        raise InputError("draw_robot draws on a 3D Axes (projection='3d')", argument="ax")
    new = ax is None
    fig, ax = _figure(ax, (8.6, 6.4), projection="3d")
    if new:
        ax.computed_zorder = False     # markers over links, springs over joints: in zorder
    tool = np.asarray(posture.position[index], dtype=float)
    pts = np.concatenate([np.zeros((1, 3)), tool[None]] + [c.path for c in chains])
    lo, hi = pts.min(axis=0), pts.max(axis=0)
    extent = float(max((hi - lo).max(), robot.length_scale * 1e-3))
    size = frame_size if frame_size is not None else 0.08 * extent
    for i, c in enumerate(chains):
        _draw_chain(ax, c, _CHAIN_COLOURS[i % len(_CHAIN_COLOURS)], size if frames else None)
        if labels:
            for at, text in _joint_labels(c.joints, 1e-9 * robot.length_scale):
                ax.text(*at, f"     {text}", fontsize="x-small", zorder=8)
    ax.plot(*tool[:, None], ls="none", marker="*", ms=16, mfc="gold", mec="k", zorder=7,
            gid="tool")
    world = _draw_triad(ax, np.zeros(3), np.eye(3), 2 * size, lw=2.0, gid="world")
    for k, name in enumerate("xyz"):
        ax.text(*(2.25 * size * np.eye(3)[k]), name, color=_AXIS_COLOURS[k], fontsize="small")
    L = robot.units.get("length", "")
    for k, name in enumerate("xyz"):
        getattr(ax, f"set_{name}label")(f"{name} [{L}]")
    _cube_3d(ax, np.concatenate([pts, world]))
    if legend:
        _robot_legend(fig, ax, _legend_handles(chains), outside=new)
    rot = np.asarray(posture.rotation[index], dtype=float)
    ax.set_title(title if title is not None else
                 f"{robot.name}\nposition ({', '.join(f'{v:g}' for v in tool)}) {L}, "
                 f"rotation ({', '.join(f'{v:g}' for v in rot)}) rad", fontsize="medium")
    return _finish(fig, path, dpi)


def _draw_chain(ax, c: ChainDrawing, colour, frame_size) -> None:
    """One chain: its links, the travel of its prismatic joints (a wide pale band), its base, its
    joints by kind and (frame_size not None) their frames."""
    if len(c.strokes):
        _line_collection(ax, list(c.strokes), [colour] * len(c.strokes), 7.0, f"{c.name}/strokes",
                         alpha=0.3, zorder=1)
    ax.plot(*c.path.T, color=colour, lw=2.2, solid_capstyle="round", zorder=2,
            gid=f"{c.name}/links")
    ax.plot(*c.base[:, None], ls="none", marker="^", ms=14, mfc=colour, mec="k", zorder=3,
            gid=f"{c.name}/base")
    if frame_size is not None and c.joints:
        segments = [s for j in c.joints for s in _triad_segments(j.position, j.rotation, frame_size)]
        _line_collection(ax, segments, _AXIS_COLOURS * len(c.joints), 1.3, f"{c.name}/frames",
                         zorder=3)
    for z, (kind, (marker, face, edge, _)) in enumerate(JOINT_STYLE.items()):
        at = np.array([j.position for j in c.joints if j.kind == kind])
        if len(at):
            ax.plot(*at.T, ls="none", marker=marker, ms=_MARKER_SIZE[kind], mfc=face, mec=edge,
                    zorder=4 + z, gid=f"{c.name}/{kind}")


def _joint_labels(joints, tol) -> list:
    """``[(position (3,), "label, label")]``: the labels of the joints at each place, in chain
    order (a wrist's three joints and a beam's spring at one point make one text)."""
    places = []
    for j in joints:
        for place in places:
            if np.linalg.norm(place[0] - j.position) <= tol:
                if j.label not in place[1]:
                    place[1].append(j.label)
                break
        else:
            places.append((j.position, [j.label]))
    return [(at, ", ".join(names)) for at, names in places]


def _triad_segments(origin, rotation, size) -> list:
    """The three segments origin -> origin + size * (x, y, z axis of ``rotation``)."""
    return [np.array([origin, origin + size * rotation[:, k]]) for k in range(3)]


def _draw_triad(ax, origin, rotation, size, lw, gid) -> np.ndarray:
    """Axes x, y, z of a frame as three coloured segments; returns their end points (3, 3)."""
    segments = _triad_segments(origin, rotation, size)
    _line_collection(ax, segments, _AXIS_COLOURS, lw, gid)
    return np.array([s[1] for s in segments])


def _line_collection(ax, segments, colours, lw, gid, alpha=None, zorder=3) -> None:
    from mpl_toolkits.mplot3d.art3d import Line3DCollection

    lines = Line3DCollection(segments, colors=list(colours), linewidths=lw, alpha=alpha,
                             zorder=zorder)
    lines.set_gid(gid)
    ax.add_collection3d(lines)


def _legend_handles(chains) -> list:
    """One legend entry per chain (its links), per kind of joint drawn, the tool point and the
    frames' axes."""
    from matplotlib.lines import Line2D

    handles = [Line2D([], [], color=_CHAIN_COLOURS[i % len(_CHAIN_COLOURS)], lw=2.2,
                      marker="^", mec="k", label=f"chain {c.name} (base)")
               for i, c in enumerate(chains)]
    kinds = {j.kind for c in chains for j in c.joints}
    handles += [Line2D([], [], ls="none", marker=m, ms=7, mfc=f, mec=e, label=label)
                for kind, (m, f, e, label) in JOINT_STYLE.items() if kind in kinds]
    if any(len(c.strokes) for c in chains):
        handles.append(Line2D([], [], color="0.5", lw=7.0, alpha=0.3,
                              label="prismatic joint travel"))
    handles.append(Line2D([], [], ls="none", marker="*", ms=12, mfc="gold", mec="k",
                          label="tool point"))
    handles += [Line2D([], [], color=col, lw=1.5, label=f"{n} axis (frames)")
                for n, col in zip("xyz", _AXIS_COLOURS)]
    return handles


def _robot_legend(fig, ax, handles, outside: bool) -> None:
    """The legend: right of the axes on a figure of its own (the layout keeps the left 74 % for
    the axes), else in the axes' upper left corner."""
    if not outside:
        ax.legend(handles=handles, loc="upper left", fontsize="x-small", framealpha=0.85)
        return
    fig.get_layout_engine().set(rect=(0.0, 0.0, 0.74, 1.0))
    fig.legend(handles=handles, loc="upper left", bbox_to_anchor=(0.745, 0.93),
               fontsize="x-small", frameon=False)


def _cube_3d(ax, pts) -> None:
    """Equal scales on the three axes: a cube around ``pts`` (k, 3), 5 % margin."""
    lo, hi = pts.min(axis=0), pts.max(axis=0)
    centre, half = (lo + hi) / 2, 0.55 * float(max((hi - lo).max(), 1e-12))
    ax.set_xlim(centre[0] - half, centre[0] + half)
    ax.set_ylim(centre[1] - half, centre[1] + half)
    ax.set_zlim(centre[2] - half, centre[2] + half)
    ax.set_box_aspect((1, 1, 1))
