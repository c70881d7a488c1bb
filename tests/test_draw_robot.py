"""The drawing of a robot at a posture (:func:`pkmstiff.plots.draw_robot`, ``pkmstiff draw``) and the
joint frames it is drawn from (:func:`pkmstiff.kinematics.op_frames`): the frames against the
forward kinematics, the drawing's geometry against the posture (every chain from its base to the
tool point, its joints by kind), the figure's artists, legend, title and equal scales, the PNG,
and the command's files and errors."""

from __future__ import annotations

import io
import struct
from pathlib import Path

import numpy as np
import pytest

import pkmstiff
from pkmstiff.cli import main
from pkmstiff.errors import InputError, PkmstiffError
from pkmstiff.kinematics import forward, op_frames

ROOT = Path(__file__).resolve().parents[1]
EXAMPLES = ROOT / "examples"
#: (file, a reachable pose (position, rotation))
CASES = {
    "orthoglide_3puu.yaml": ([0.0, 0, 0], [0.0, 0, 0]),
    "orthoglide_3prpar.yaml": ([50.0, -20, 10], [0.0, 0, 0]),
    "serial_arm.yaml": ([700.0, 100, 350], [0.0, 0, 0]),
    "gough_stewart_6ups.yaml": ([5.0, -10, 600], [0.1, 0, -0.05]),
}
#: per file: each chain's number of joint marks by kind (actuated, passive, spring)
MARKS = {
    "orthoglide_3puu.yaml": (1, 2, 2),      # P, U U; foot and leg beam springs
    "orthoglide_3prpar.yaml": (1, 4, 1),    # P, R Pa R (the parallelogram's two hinges); foot
    "serial_arm.yaml": (6, 0, 2),           # J1-J6; upper arm and forearm beams
    "gough_stewart_6ups.yaml": (1, 2, 0),   # U P S
}


def load(name):
    robot = pkmstiff.load(EXAMPLES / name)
    position, rotation = CASES[name]
    return robot, robot.posture(position, rotation=rotation)


# -- the joint frames ----------------------------------------------------------------------------
@pytest.mark.parametrize("name", list(CASES))
def test_op_frames_are_the_forward_kinematics(name):
    """A_{k-1} C_k is the frame op k acts in (forward's op_origin, op_axis), A_{n-1} C_n the
    tool frame; on a batch of random joint values (exact arithmetic: the same products)."""
    robot = pkmstiff.load(EXAMPLES / name)
    rng = np.random.default_rng(7)
    for chain in robot.chains:
        x = rng.uniform(-1, 1, (5, chain.n_vars)) * np.where(
            [v.prismatic for v in chain.variables], 100.0, 1.0)
        R, P = op_frames(chain, x)
        assert R.shape == (5, chain.n_ops, 3, 3) and P.shape == (5, chain.n_ops, 3)
        C = chain.constants
        Rb = np.concatenate([np.broadcast_to(C[0, :3, :3], (5, 1, 3, 3)),
                             R[:, :-1] @ C[1:-1, :3, :3]], axis=1)
        Pb = np.concatenate([np.broadcast_to(C[0, :3, 3], (5, 1, 3)),
                             P[:, :-1] + np.einsum("nkij,kj->nki", R[:, :-1], C[1:-1, :3, 3])],
                            axis=1)
        fk = forward(chain, x)
        # a product of n_ops rotations and constants: a few roundings of a unit entry per step
        tol = 16 * chain.n_ops * np.finfo(float).eps
        # positions: that, times the reach (the length scale and the prismatic values, <= 100)
        reach = max(robot.length_scale, 100.0) * chain.n_ops
        assert np.allclose(Pb, fk.op_origin, rtol=0, atol=tol * reach)  # rounding x reach
        axes = np.stack([Rb[:, k, :, a % 3] for k, a in enumerate(chain.op_axes)], axis=1)
        assert np.allclose(axes, fk.op_axis, rtol=0, atol=tol)  # rounding of unit entries
        assert np.allclose(P[:, -1] + np.einsum("nij,j->ni", R[:, -1], C[-1, :3, 3]),
                           fk.position, rtol=0, atol=tol * reach)  # rounding x reach
        assert np.allclose(R[:, -1] @ C[-1, :3, :3], fk.rotation, rtol=0, atol=tol)  # rounding
        assert np.allclose(R @ np.swapaxes(R, -1, -2), np.eye(3), rtol=0, atol=tol)  # rounding


# -- the geometry drawn --------------------------------------------------------------------------
@pytest.mark.parametrize("name", list(CASES))
def test_every_chain_goes_from_its_base_to_the_tool_point(name):
    from pkmstiff.plots import robot_geometry

    robot, posture = load(name)
    chains = robot_geometry(robot, posture)
    assert [c.name for c in chains] == [c.name for c in robot.chains]
    tool = posture.position[0]
    for c, chain in zip(chains, robot.chains):
        assert np.array_equal(c.path[0], c.base)
        assert np.array_equal(c.base, chain.constants[0, :3, 3])
        # the IK closes every chain at the pose to its tolerance (1e-10 of the length scale)
        assert np.allclose(c.path[-1], tool, rtol=0, atol=1e-8 * robot.length_scale)
        counts = tuple(sum(j.kind == k for j in c.joints) for k in ("actuated", "passive", "spring"))
        assert counts == MARKS[name], c.name
        for j in c.joints:
            assert np.allclose(j.rotation.T @ j.rotation, np.eye(3), atol=1e-12)


def test_a_prismatic_joint_is_drawn_with_its_stroke():
    """The 3-PUU's actuators slide along x, y, z: one stroke per chain, as long as the actuated
    coordinate, along the chain's axis, ending at the actuated joint's mark."""
    from pkmstiff.plots import robot_geometry

    robot, posture = load("orthoglide_3puu.yaml")
    for c, axis in zip(robot_geometry(robot, posture), range(3)):
        assert c.strokes.shape == (1, 2, 3)
        d = c.strokes[0, 1] - c.strokes[0, 0]
        q = float(posture.actuated(c.name)[0])
        assert np.linalg.norm(d) == pytest.approx(abs(q), rel=1e-12)
        assert np.allclose(np.abs(d) / abs(q), np.eye(3)[axis], atol=1e-12)
        actuated = [j for j in c.joints if j.kind == "actuated"]
        assert np.array_equal(actuated[0].position, c.strokes[0, 1])


def test_a_link_in_segments_has_a_spring_mark_per_segment(tmp_path):
    text = (EXAMPLES / "orthoglide_3puu_links.yaml").read_text(encoding="utf-8")
    assert text.count("segments: auto}") == 2
    path = tmp_path / "links3.yaml"
    path.write_text(text.replace("segments: auto}", "segments: 3}"), encoding="utf-8")
    from pkmstiff.plots import robot_geometry

    robot = pkmstiff.load(path)
    for c in robot_geometry(robot, robot.posture([0.0, 0, 0])):
        springs = [j for j in c.joints if j.kind == "spring"]
        assert [j.label for j in springs] == ["foot"] * 3 + ["leg"] * 3
        # the leg's three springs are at three places along the leg, a third of it apart
        gaps = np.linalg.norm(np.diff([j.position for j in springs[3:]], axis=0), axis=1)
        assert gaps == pytest.approx([310.25 / 3] * 2, rel=1e-9)


# -- the figure ----------------------------------------------------------------------------------
matplotlib = pytest.importorskip("matplotlib")


def segments(collection) -> np.ndarray:
    """The 3D segments (k, 2, 3) of a Line3DCollection (``get_segments`` gives the projected 2D
    ones, and only after a draw)."""
    return np.asarray(collection._segments3d, dtype=float)


def artists(fig):
    """gid -> artist of the drawing's axes (lines and collections)."""
    ax = fig.axes[0]
    found = {}
    for a in list(ax.lines) + list(ax.collections):
        if a.get_gid():
            assert a.get_gid() not in found, a.get_gid()
            found[a.get_gid()] = a
    return found


@pytest.mark.parametrize("name", list(CASES))
def test_the_figure_has_every_chain_joint_and_the_tool(name):
    from pkmstiff import plots

    robot, posture = load(name)
    fig = plots.draw_robot(robot, posture)
    ax = fig.axes[0]
    drawn = artists(fig)
    kinds = ("actuated", "passive", "spring")
    for chain, geometry in zip(robot.chains, plots.robot_geometry(robot, posture)):
        links = drawn.pop(f"{chain.name}/links")
        assert np.allclose(np.array(links.get_data_3d()).T, geometry.path)
        drawn.pop(f"{chain.name}/base")
        for kind, n in zip(kinds, MARKS[name]):
            if n:
                marks = drawn.pop(f"{chain.name}/{kind}")
                assert len(marks.get_data_3d()[0]) == n
                assert marks.get_marker() == plots.JOINT_STYLE[kind][0]
            else:
                assert f"{chain.name}/{kind}" not in drawn
        frames = drawn.pop(f"{chain.name}/frames")
        assert len(segments(frames)) == 3 * sum(MARKS[name])
        if len(geometry.strokes):
            assert np.array_equal(segments(drawn.pop(f"{chain.name}/strokes")), geometry.strokes)
    tool = drawn.pop("tool")
    assert np.array(tool.get_data_3d()).ravel().tolist() == posture.position[0].tolist()
    world = drawn.pop("world")
    ends = np.array([s[1] - s[0] for s in segments(world)])
    assert np.allclose(ends / np.linalg.norm(ends, axis=1)[:, None], np.eye(3))
    assert drawn == {}, f"artists not accounted for: {sorted(drawn)}"
    # the legend: one entry per chain and per kind of joint drawn, the tool point
    legend = [t.get_text() for lg in fig.legends + ([ax.get_legend()] if ax.get_legend() else [])
              for t in lg.get_texts()]
    assert [t for t in legend if t.startswith("chain ")] == \
        [f"chain {c.name} (base)" for c in robot.chains]
    for kind, n in zip(kinds, MARKS[name]):
        assert (plots.JOINT_STYLE[kind][3] in legend) == (n > 0)
    assert "tool point" in legend
    # the title names the robot and the pose; the three axes have one scale
    x, y, z = posture.position[0]
    assert ax.get_title().startswith(robot.name + "\n")
    assert f"position ({x:g}, {y:g}, {z:g}) mm" in ax.get_title()
    spans = [np.diff(lim)[0] for lim in (ax.get_xlim(), ax.get_ylim(), ax.get_zlim())]
    assert spans == pytest.approx([spans[0]] * 3, rel=1e-12)
    assert np.allclose(ax.get_box_aspect() / ax.get_box_aspect()[0], 1.0)


def png_size(path: Path):
    data = path.read_bytes()
    assert data[:8] == b"\x89PNG\r\n\x1a\n", "not a PNG file"
    return struct.unpack(">II", data[16:24])


def test_png_and_options(tmp_path):
    from pkmstiff import plots

    robot, posture = load("serial_arm.yaml")
    fig = plots.draw_robot(robot, posture, labels=True, frames=False, path=tmp_path / "arm.png")
    w, h = png_size(tmp_path / "arm.png")
    assert 600 <= w <= 2000 and 500 <= h <= 2000
    assert (tmp_path / "arm.png").stat().st_size > 30_000      # not blank
    assert "arm/frames" not in artists(fig)
    texts = [t.get_text().strip() for t in fig.axes[0].texts]
    assert "upper_arm, J3" in texts and "forearm, J4, J5, J6" in texts
    # on an Axes of the caller's: the legend inside it
    from matplotlib.figure import Figure

    ax = Figure().add_subplot(projection="3d")
    assert plots.draw_robot(robot, posture, ax=ax, title="mine") is ax.figure
    assert ax.get_title() == "mine" and ax.get_legend() is not None


def test_errors(puu, prpar):
    from pkmstiff import plots
    from matplotlib.figure import Figure

    posture = puu.posture([[0.0, 0, 0], [10, 0, 0]])
    plots.draw_robot(puu, posture, index=1)
    with pytest.raises(InputError, match="flat posture index from 0 to 1, got 2"):
        plots.draw_robot(puu, posture, index=2)
    with pytest.raises(InputError, match="solved for another robot"):
        plots.draw_robot(prpar, posture)
    with pytest.raises(InputError, match="Posture"):
        plots.draw_robot(puu, [0.0, 0, 0])
    with pytest.raises(InputError, match="3D Axes"):
        plots.draw_robot(puu, posture, ax=Figure().add_subplot())
    far = puu.posture([[0.0, 0, 0], [900, 0, 0]], on_unreachable="mark")
    with pytest.raises(PkmstiffError, match="posture 1 is unreachable"):
        plots.draw_robot(puu, far, index=1)
    with pytest.raises(InputError, match=r"\.png, \.svg or \.pdf"):
        plots.draw_robot(puu, posture, path="robot.jpg")


# -- pkmstiff draw -------------------------------------------------------------------------------
def run(argv, capsys):
    out = io.StringIO()
    status = main([str(a) for a in argv], out=out)
    captured = capsys.readouterr()
    return status, out.getvalue(), captured.err


def test_cli_writes_the_picture(tmp_path, capsys, monkeypatch):
    png = tmp_path / "robot.png"
    status, out, err = run(["draw", EXAMPLES / "orthoglide_3puu.yaml", "--at", 0, 0, 0,
                            "-o", png], capsys)
    assert (status, out, err) == (0, f"wrote {png}\n", "")
    png_size(png)
    status, out, _ = run(["draw", EXAMPLES / "gough_stewart_6ups.yaml", "--at", 0, 0, 600,
                          "--rotation", "5deg", 0, -0.05, "--labels", "-o", tmp_path / "gs.svg"],
                         capsys)
    assert status == 0 and (tmp_path / "gs.svg").read_text().lstrip().startswith("<?xml")
    monkeypatch.chdir(tmp_path)                  # default: the robot file's name, here
    status, out, _ = run(["draw", EXAMPLES / "serial_arm.yaml", "--at", 700, 100, 350], capsys)
    assert status == 0 and out == "wrote serial_arm.png\n"
    png_size(tmp_path / "serial_arm.png")


@pytest.mark.parametrize("argv, status, message", [
    (["--at", 0, 0, 0, "-o", "robot.jpg"], 2, "-o writes .png, .svg or .pdf; got 'robot.jpg'"),
    (["--at", 0, 0, 0, "-o", "no_such_dir/robot.png"], 2, "cannot write picture"),
    (["--at", 900, 0, 0, "-o", "robot.png"], 3, "cannot reach the pose"),
])
def test_cli_errors(tmp_path, capsys, monkeypatch, argv, status, message):
    monkeypatch.chdir(tmp_path)
    code, out, err = run(["draw", EXAMPLES / "orthoglide_3puu.yaml", *argv], capsys)
    assert code == status and out == ""
    assert err.startswith("pkmstiff: error: ") and message in err and "Traceback" not in err
    assert not (tmp_path / "robot.png").exists()


def test_cli_usage_error(capsys):
    with pytest.raises(SystemExit) as exc:
        main(["draw", str(EXAMPLES / "orthoglide_3puu.yaml"), "--at", "0", "nan", "0"])
    assert exc.value.code == 2 and "finite" in capsys.readouterr().err
