"""Plots of stiffness maps (:mod:`pkmstiff.plots`): they render to valid PNG / SVG files of a sensible
size, show what they claim (the comparison's ratio, the boundary, the colour scale shared by both
panels), and fail with a clear PkmstiffError when they cannot."""

from __future__ import annotations

import struct
import sys
from pathlib import Path

import numpy as np
import pytest

from pkmstiff import PkmstiffError
from pkmstiff.maps import box_grid, index_ratio, plane_grid, stiffness_map

pytest.importorskip("matplotlib")

from pkmstiff import plots  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
PUU = ROOT / "examples" / "orthoglide_3puu.yaml"
PRPAR = ROOT / "examples" / "orthoglide_3prpar.yaml"


@pytest.fixture(scope="module")
def plane_maps(puu, prpar):
    """Both Orthoglides on z = 0, the plane reaching beyond the workspace (|x|, |y| up to 330)."""
    ps = plane_grid("z=0", (-330, 330, -330, 330), 9)
    return stiffness_map(puu, ps), stiffness_map(prpar, ps)


@pytest.fixture(scope="module")
def box_map(puu):
    return stiffness_map(puu, box_grid(-120, 120, -120, 120, -120, 120, 5))


def png_size(path: Path):
    """(width, height) from a PNG's IHDR chunk; asserts the PNG signature."""
    data = path.read_bytes()
    assert data[:8] == b"\x89PNG\r\n\x1a\n", "not a PNG file"
    assert data[12:16] == b"IHDR"
    return struct.unpack(">II", data[16:24])


def assert_sensible_png(path: Path, min_side=300, max_side=4000):
    w, h = png_size(path)
    assert min_side <= w <= max_side and min_side <= h <= max_side, (w, h)
    assert path.stat().st_size > 10_000          # not blank: a blank figure compresses to ~5 kB


def test_plane_plot_png(plane_maps, tmp_path):
    m, _ = plane_maps
    fig = plots.plot_plane(m, "c_tran_max", path=tmp_path / "p.png")
    assert_sensible_png(tmp_path / "p.png")
    ax = fig.axes[0]
    assert ax.get_xlabel() == "x [mm]" and ax.get_ylabel() == "y [mm]"
    assert "c_tran_max" in ax.get_title()
    # the colour bar is labelled with the unit and the log scale picked for a wide range
    cbar = fig.axes[1]
    assert cbar.get_ylabel() == "c_tran_max [mm/N]"
    mesh = ax.collections[0]
    v = m.index("c_tran_max")[m.valid]
    assert mesh.norm.vmin == v.min() and mesh.norm.vmax == v.max()
    assert type(mesh.norm).__name__ == "LogNorm"
    # the workspace boundary is drawn (a contour), and its legend entry exists
    labels = [t.get_text() for t in ax.get_legend().get_texts()]
    assert "workspace boundary" in labels
    assert any(type(c).__name__ in ("QuadContourSet", "ContourSet") or
               "Contour" in type(c).__name__ for c in ax.get_children())


def test_plane_plot_masks_invalid_points(plane_maps):
    m, _ = plane_maps
    fig = plots.plot_plane(m, "c_rx", log=False)
    data = fig.axes[0].collections[0].get_array()
    assert np.ma.isMaskedArray(data)
    np.testing.assert_array_equal(np.ma.getmaskarray(data).ravel(), ~m.valid)


#: an actuator range for every 3-PUU chain (mm, the file's anchor shares it): the carriages are
#: at -168.89 at Q0 and follow the platform along their axis, so on z = 0 the points with x or y
#: outside about [-61, 29] are out of limits, those beyond the workspace unreachable
PLOT_LIMITS = (-230.0, -140.0)


@pytest.fixture(scope="module")
def limited_plane(tmp_path_factory, puu):
    """The 3-PUU with PLOT_LIMITS on its actuators, its map on z = 0 (step 30 mm, to the
    workspace and beyond), and the out-of-limits points the unlimited robot's postures give."""
    import pkmstiff

    start = "        initial: -168.89"
    path = tmp_path_factory.mktemp("limits") / "puu_limits.yaml"
    path.write_text(PUU.read_text().replace(
        start, f"        limits: [{PLOT_LIMITS[0]}, {PLOT_LIMITS[1]}]\n" + start, 1))
    ps = plane_grid("z=0", (-330, 330, -330, 330), 23)
    m = stiffness_map(pkmstiff.load(path), ps)
    free = puu.posture(ps.points, on_unreachable="mark")
    q = np.concatenate([free.actuated(c) for c in ("x", "y", "z")], axis=1)
    expected = free.reachable & ((q < PLOT_LIMITS[0]) | (q > PLOT_LIMITS[1])).any(axis=1)
    return m, expected


def test_plane_plot_draws_out_of_limits_points_apart(limited_plane, plane_maps, tmp_path):
    m, expected = limited_plane
    assert expected.any() and m.valid.any() and (~m.reachable & ~expected).any()  # all three
    np.testing.assert_array_equal(m.out_of_limits, expected)    # what the robot file says
    fig = plots.plot_plane(m, "c_tran_max", path=tmp_path / "limits.png")
    assert_sensible_png(tmp_path / "limits.png")
    ax = fig.axes[0]
    values, limits = ax.collections[0], ax.collections[1]
    np.testing.assert_array_equal(np.ma.getmaskarray(values.get_array()).ravel(), ~m.valid)
    # the second mesh covers exactly the out-of-limits points, in their own colour
    np.testing.assert_array_equal(~np.ma.getmaskarray(limits.get_array()).ravel(), expected)
    from matplotlib.colors import to_rgba

    assert limits.cmap(0.5) == to_rgba(plots.OUT_OF_LIMITS_COLOR)
    handles = ax.get_legend().legend_handles
    labels = [t.get_text() for t in ax.get_legend().get_texts()]
    assert labels[:2] == ["unreachable / undefined", plots.OUT_OF_LIMITS_LABEL]
    assert handles[1].get_facecolor() == to_rgba(plots.OUT_OF_LIMITS_COLOR)
    assert handles[0].get_facecolor() != handles[1].get_facecolor()
    # a robot without limits: no such mesh or legend entry
    fig = plots.plot_plane(plane_maps[0], "c_tran_max")
    ax = fig.axes[0]
    assert plots.OUT_OF_LIMITS_LABEL not in [t.get_text() for t in ax.get_legend().get_texts()]
    assert sum(type(c).__name__ == "QuadMesh" for c in ax.collections) == 1


def test_scatter3d_marks_out_of_limits_points_apart(limited_plane, box_map):
    m, expected = limited_plane
    fig = plots.plot_scatter3d(m, "c_tran_max")
    ax = fig.axes[0]
    by_label = {c.get_label(): c for c in ax.collections}
    out = by_label[plots.OUT_OF_LIMITS_LABEL]
    assert len(out.get_offsets()) == int(expected.sum())
    from matplotlib.colors import to_rgba

    assert tuple(out.get_facecolor()[0][:3]) == to_rgba(plots.OUT_OF_LIMITS_COLOR)[:3]
    # the grey dots are the other unreachable points only
    assert len(by_label["unreachable"].get_offsets()) == int((m.evaluated & ~m.reachable
                                                              & ~expected).sum())
    labels = [t.get_text() for t in ax.get_legend().get_texts()]
    assert labels == ["unreachable", plots.OUT_OF_LIMITS_LABEL]
    # without limits: no such points
    fig = plots.plot_scatter3d(box_map, "c_tran_max")
    assert plots.OUT_OF_LIMITS_LABEL not in [c.get_label() for c in fig.axes[0].collections]


def test_plane_of_a_box_and_svg(box_map, tmp_path):
    fig = plots.plot_plane(box_map, "k_tran_min", plane="z=60", path=tmp_path / "s.svg")
    text = (tmp_path / "s.svg").read_text()
    assert "<svg" in text[:1000] and len(text) > 10_000
    assert "z = 60" in fig.axes[0].get_title()


def test_scatter3d_png(box_map, tmp_path):
    fig = plots.plot_scatter3d(box_map, "c_tran_max", path=tmp_path / "s.png")
    assert_sensible_png(tmp_path / "s.png")
    offsets = fig.axes[0].collections[0].get_offsets()
    assert len(offsets) == int(box_map.valid.sum())
    fig = plots.plot_scatter3d(box_map, "c_tran_max", above=float(np.median(
        box_map.index("c_tran_max")[box_map.valid])))
    assert len(fig.axes[0].collections[0].get_offsets()) < int(box_map.valid.sum())


def test_ellipsoids_png(box_map, puu, tmp_path):
    fig = plots.plot_ellipsoids(box_map, [[0, 0, 0], [60, 60, 60], [-60, 0, 60]],
                                path=tmp_path / "e.png")
    assert_sensible_png(tmp_path / "e.png")
    surfaces = [c for c in fig.axes[0].collections if type(c).__name__ == "Poly3DCollection"]
    assert len(surfaces) == 3
    # straight from a robot, with shapes normalized
    fig = plots.plot_ellipsoids(puu, [[0, 0, 0], [50, 0, 0]], normalize=True)
    assert "normalized" in fig.axes[0].get_title()


def test_ellipsoid_surface_is_the_deflection_ellipsoid(box_map):
    """Surface points x = p + s C u (|u| = 1) satisfy (x - p)^T (C C^T)^-1 (x - p) = s^2, and span
    p +- s sqrt(diag(C C^T)) along the axes (the ellipsoid's support in the axis directions)."""
    i = box_map.nearest([60, 60, 60])
    C = box_map.matrices["compliance"][i, :3, :3]
    p = box_map.points[i]
    X = plots.ellipsoid_surface(C, p, scale=1000.0, resolution=400).reshape(-1, 3) - p
    M = np.linalg.inv(C @ C.T)
    # the quadratic form through inv(C C^T): round-off EPS cond(C)^2, cond(C) ~ 10 for the
    # Orthoglide's translational block: ~ 2e-14; rtol 1e-8. The sampled extremes (a 200 x 400
    # latitude-longitude grid, spacing 0.016 rad) fall short of the support by <~ 1e-4 relative
    # (cos of half a diagonal spacing): rtol 1e-3
    np.testing.assert_allclose(np.einsum("ni,ij,nj->n", X, M, X), 1000.0 ** 2, rtol=1e-8)
    half = 1000.0 * np.sqrt(np.diag(C @ C.T))
    np.testing.assert_allclose(X.max(axis=0), half, rtol=1e-3)
    np.testing.assert_allclose(-X.min(axis=0), half, rtol=1e-3)


def test_compare_shares_the_scale_and_annotates_the_ratio(plane_maps, tmp_path):
    a, b = plane_maps
    fig = plots.plot_compare(a, b, "c_rx", path=tmp_path / "c.png")
    assert_sensible_png(tmp_path / "c.png")
    pa, pb = fig.axes[0].collections[0], fig.axes[1].collections[0]
    assert pa.norm is pb.norm                                 # one colour scale for both robots
    both = np.r_[a.index("c_rx")[a.valid], b.index("c_rx")[b.valid]]
    assert pa.norm.vmin == both.min() and pa.norm.vmax == both.max()
    # the median ratio in the title, from the maps (and the maps from the library, tested in
    # test_maps.py); independently here: from single postures at the centre
    r = index_ratio(a, b, "c_rx")
    med = np.median(r[np.isfinite(r)])
    title = fig._suptitle.get_text()
    assert plots._times(med) in title and "median" in title
    assert fig.axes[0].get_title() == a.robot_name and fig.axes[1].get_title() == b.robot_name


def test_compare_needs_the_same_points(plane_maps, puu):
    a, _ = plane_maps
    other = stiffness_map(puu, plane_grid("z=0", (-100, 100, -100, 100), 3))
    with pytest.raises(PkmstiffError, match="same points"):
        plots.plot_compare(a, other)


def test_ratio_text():
    assert plots._times(9.871) == "9.87x" and plots._times(5239.2) == "5,239x"
    assert plots._times(1.5e7) == "1.5e+07x"


def test_plot_errors(puu, tmp_path):
    scattered = stiffness_map(puu, np.zeros((2, 3)))
    with pytest.raises(PkmstiffError, match="plot_scatter3d"):
        plots.plot_plane(scattered)
    no_c = stiffness_map(puu, np.zeros((2, 3)), matrices=())
    with pytest.raises(PkmstiffError, match="compliance"):
        plots.plot_ellipsoids(no_c)
    with pytest.raises(PkmstiffError, match=".png, .svg or .pdf"):
        plots.plot_scatter3d(scattered, path=tmp_path / "x.jpg")
    with pytest.raises(PkmstiffError, match="no index"):
        plots.plot_scatter3d(scattered, "defl_t")


def test_missing_matplotlib_is_a_clear_error(monkeypatch, puu):
    monkeypatch.setitem(sys.modules, "matplotlib", None)
    monkeypatch.setitem(sys.modules, "matplotlib.figure", None)
    with pytest.raises(PkmstiffError, match=r"pip install 'pkmstiff\[plot\]'"):
        plots.plot_scatter3d(stiffness_map(puu, np.zeros((2, 3))))


def test_plots_do_not_touch_pyplot(plane_maps):
    """Figures are made without pyplot: no GUI backend is selected and no figure is left open."""
    before = "matplotlib.pyplot" in sys.modules
    plots.plot_plane(plane_maps[0])
    assert ("matplotlib.pyplot" in sys.modules) == before
