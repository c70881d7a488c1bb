"""The ``link`` element (issue 13): a straight beam link as one tip spring or as n segments.

Independent truths used here:

* beam theory in closed form: a clamped beam's tip compliance is the sum of its parts' tip
  compliances carried rigidly to the tip (the unloaded results cannot depend on the number of
  segments), and the cantilever *beam-column* under an axial force P and a small lateral tip force
  V has the tip deflection ``delta = (V/P) (L - tanh(kL)/k)`` in tension, ``(V/|P|) (tan(kL)/k -
  L)`` in compression (``k^2 = |P|/EI``), buckling at ``P = pi^2 EI / (4 L^2)``;
* the robot file's own pair ``fixed: {tx: L}`` + ``spring: NAME``, which ``link: NAME`` must equal;
* the convergence order of the discretisation (second order: 4x per doubling) and Richardson
  extrapolation, which must then improve on the finest result.
"""

from __future__ import annotations

import copy
import warnings

import numpy as np
import pytest
import yaml

import pkmstiff
from helpers import EPS, EXAMPLES, twist_scale
from pkmstiff import RobotFileError, RobotFileWarning
from pkmstiff.errors import ConvergenceError, InputError, InstabilityError
from pkmstiff.links import sections as sec
from pkmstiff.links.beams import beam_compliance
from pkmstiff.links.multibeam import BeamSegment, multibeam_compliance
from pkmstiff.links.straight import BeamPiece, StraightLink, carry_along_x
from pkmstiff.loaded.segments import FIRST_LEVEL, FIRST_LEVEL_TOL, carry_posture
from pkmstiff.model import ChainBuilder, with_link_segments
from pkmstiff.robot import Robot
from pkmstiff.transforms import SEGMENT_ORDERS, segment_spring
from pkmstiff.robotfile import read_robot_dict, robot_from_dict

PUU = EXAMPLES / "orthoglide_3puu.yaml"
POINTS = {"Q0": [0.0, 0.0, 0.0], "Q1": [-73.65] * 3, "Q2": [126.35] * 3}
ALU = (70000.0, 26000.0)


def linked(segments, *, path=PUU, pair=False):
    """The 3-PUU file with each ``fixed ... {tx: L}`` + ``spring: NAME`` pair written as
    ``link: {spring: NAME, segments: ...}`` (the rotation before the translation kept as its own
    element); ``pair=True``: the pairs kept, with that rotation split off the same way (so that
    the constant transforms are multiplied in the same order as with the links)."""
    data = read_robot_dict(path)
    data = copy.deepcopy(data)
    elements = []
    for e in data["chains"][0]["elements"]:
        fixed = e.get("fixed")
        if fixed == [{"rz": "180deg"}, {"tx": 166.789}]:
            elements.append({"fixed": {"rz": "180deg"}})
            if pair:
                elements.append({"fixed": {"tx": 166.789}})
            continue
        if fixed == {"tx": 310.25} and not pair:
            continue
        if "spring" in e and not pair:
            e = {"link": e["spring"] if segments is None else {"spring": e["spring"],
                                                               "segments": segments}}
        elements.append(e)
    for chain in data["chains"]:
        chain["elements"] = elements
    return robot_from_dict(data)


# -- the link model ------------------------------------------------------------------------------
def test_carry_along_x_is_the_rigid_body_motion_of_a_twist():
    # a twist (v, w) at the origin is (v + w x r, w) at r = (d, 0, 0); C' = A C A^T carries it
    rng = np.random.default_rng(1)
    d = 37.5
    for _ in range(5):
        t = rng.normal(size=6)
        B = rng.normal(size=(6, 6))
        C = B @ B.T
        f = np.linalg.solve(C, t)  # the wrench at the origin that gives the twist t
        # the same wrench about r, (F, M - r x F), through the carried compliance gives the
        # twist moved to r
        r = np.array([d, 0.0, 0.0])
        f_at_r = np.concatenate([f[:3], f[3:] - np.cross(r, f[:3])])
        moved = np.concatenate([t[:3] + np.cross(t[3:], r), t[3:]])
        assert np.allclose(carry_along_x(C, d) @ f_at_r, moved, rtol=0, atol=1e3 * EPS * (
            np.abs(C).max() * np.abs(f).max() * (1 + d) ** 2))  # round-off of two 6x6 products


@pytest.mark.parametrize("model", ["euler-bernoulli", "timoshenko"])
@pytest.mark.parametrize("n", [2, 3, 8])
def test_parts_of_a_uniform_beam_compose_to_the_whole_beam(model, n):
    piece = BeamPiece(310.25, *ALU, sec.circle(15.9), model=model, rotation=0.3)
    link = StraightLink([piece])
    whole = beam_compliance(310.25, *ALU, sec.circle(15.9), model=model, rotation=0.3)
    cuts = np.linspace(0.0, 310.25, n + 1)
    parts = sum(carry_along_x(link.compliance(a, b), 310.25 - b) for a, b in zip(cuts, cuts[1:]))
    # polynomial entries of size up to L^3/EI, summed over n parts: a few roundings each
    assert np.abs(parts - whole).max() <= 100 * n * EPS * np.abs(whole).max()


def test_one_piece_whole_link_has_the_beam_springs_bits():
    piece = BeamPiece(166.789, *ALU, sec.rectangle(14.0294, 46.973))
    K_file = np.linalg.inv(beam_compliance(166.789, *ALU, sec.rectangle(14.0294, 46.973)))
    assert np.array_equal(StraightLink([piece]).stiffness(), 0.5 * (K_file + K_file.T))


def test_collinear_pieces_equal_the_multibeam_link():
    pieces = [BeamPiece(80.0, 210000.0, 81000.0, sec.circle(20.0)),
              BeamPiece(45.0, 210000.0, 81000.0, sec.tube(30.0, 22.0), model="timoshenko"),
              BeamPiece(60.0, 70000.0, 26000.0, sec.rectangle(12.0, 30.0), rotation=0.4)]
    C_multi, end = multibeam_compliance([BeamSegment(p.length, p.compliance(p.length))
                                         for p in pieces])
    C = StraightLink(pieces).compliance()
    assert np.allclose(end[:3, 3], [185.0, 0.0, 0.0])
    # two independent compositions (chain Jacobian vs closed-form carry) of entries ~L^3/EI
    assert np.abs(C - C_multi).max() <= 1e3 * EPS * np.abs(C).max()


def test_straight_link_rejects_bad_parts():
    link = StraightLink([BeamPiece(100.0, *ALU, sec.circle(10.0))], scale=2.0)
    with pytest.raises(InputError):
        link.compliance(50.0, 50.0)
    with pytest.raises(InputError):
        StraightLink([])
    with pytest.raises(InputError):
        StraightLink([BeamPiece(100.0, *ALU, sec.circle(10.0))], scale=0.0)
    # scale divides the compliance
    plain = StraightLink([BeamPiece(100.0, *ALU, sec.circle(10.0))])
    assert np.allclose(link.compliance(), plain.compliance() / 2.0, rtol=10 * EPS, atol=0)


# -- the robot file --------------------------------------------------------------------------------
def test_link_name_is_the_pair_bit_for_bit():
    pair, link = linked(None, pair=True), linked(None)
    assert [e.kind for e in link.chains[0].elements].count("link") == 2
    assert [b.name for b in pair.chains[0].springs] == [b.name for b in link.chains[0].springs]
    assert [v.label for v in pair.chains[0].variables] == \
        [v.label for v in link.chains[0].variables]
    for p in POINTS.values():
        Pp, Pl = pair.posture(p), link.posture(p)
        assert all(np.array_equal(a, b) for a, b in zip(Pp.variables, Pl.variables))
        assert np.array_equal(pair.stiffness(Pp).stiffness, link.stiffness(Pl).stiffness)
        a = pair.loaded(Pp, displacement=[0.5, 0.5, 0.5, 0, 0, 0])
        b = link.loaded(Pl, displacement=[0.5, 0.5, 0.5, 0, 0, 0])
        assert np.array_equal(a.wrench, b.wrench) and np.array_equal(a.stiffness, b.stiffness)
    # the shipped file multiplies Rz(pi) Tx(L) in one constant: the same to round-off
    shipped = pkmstiff.load(PUU)
    K0 = shipped.stiffness(shipped.posture(POINTS["Q1"])).stiffness
    K1 = link.stiffness(link.posture(POINTS["Q1"])).stiffness
    # round-off of a 4x4 product order, through IK and eq. 9 (condition ~1e4 of the scaled K)
    assert np.abs(K1 - K0).max() <= 1e6 * EPS * np.abs(K0).max()


def test_segment_spring_composes_to_the_tip_stiffness():
    # the spring at a segment's middle, carried rigidly forward over the other half, is the
    # segment's tip compliance (the unloaded exactness of link elements); for a uniform beam the
    # middle is the elastic centre: the carried matrix is diagonal
    piece = BeamPiece(80.0, *ALU, sec.rectangle(14.0, 47.0))
    C_tip = piece.compliance(80.0)
    K_mid, order = segment_spring(np.linalg.inv(C_tip), 80.0, 0)
    C = carry_along_x(np.linalg.inv(K_mid), 40.0)
    # two 6x6 inversions and products of a compliance with entries over ~1e6 of range
    assert np.abs(C - C_tip).max() <= 1e-10 * np.abs(C_tip).max()
    off = K_mid - np.diag(np.diag(K_mid))
    assert np.abs(off).max() <= 1e-9 * np.abs(K_mid).max()  # the same round-off, relative
    assert order == SEGMENT_ORDERS[0] and segment_spring(K_mid, 80.0, 1)[1] == (0, 1, 2, 5, 4, 3)


def test_segment_rotations_are_the_elementary_products_in_each_order():
    from scipy.spatial.transform import Rotation

    from pkmstiff.loaded.segments import _segment_rotations

    angles = np.random.default_rng(3).uniform(-2.0, 2.0, size=(3, 5, 3))
    R = _segment_rotations(angles)
    for m in range(3):
        for i in range(5):
            a = angles[m, i]
            # intrinsic XYZ = Rx(a) Ry(b) Rz(c); intrinsic ZYX of (c, b, a) = Rz(c) Ry(b) Rx(a)
            ref = (Rotation.from_euler("XYZ", a) if i % 2 == 0
                   else Rotation.from_euler("ZYX", a[::-1])).as_matrix()
            assert np.abs(R[m, i] - ref).max() <= 16 * EPS  # products of three rotations


@pytest.mark.parametrize("n", [2, 5, 16])
def test_unloaded_results_do_not_depend_on_the_segments(n):
    lumped, split = pkmstiff.load(PUU), linked(n)
    assert split.chains[0].n_vars == lumped.chains[0].n_vars + 2 * 6 * (n - 1)
    for p in POINTS.values():
        C0 = np.linalg.inv(lumped.stiffness(lumped.posture(p)).stiffness)
        C = np.linalg.inv(split.stiffness(split.posture(p)).stiffness)
        # issue 13's contract is 1e-9; the round-off of composing n inverted segment springs is
        # ~cond * n * eps with cond ~1e4 (scaled chain compliance): ~3e-13 measured
        assert np.abs(C - C0).max() <= 1e-9 * np.abs(C0).max()


@pytest.mark.parametrize("point, d, levels", [("Q2", 2.0, (2, 4, 8, 16)),
                                               ("Q1", 5.0, (4, 8, 16, 32))])
def test_loaded_results_converge_at_second_order_in_the_segments(point, d, levels):
    # the discretisation error of n segments falls as 1/n^2: successive differences shrink ~4x.
    # At Q1 under 5 mm the legs bend in two planes and twist: springs at the segment tips with
    # one fixed rotation order converged there at first order (ratios 2.6, 2.3 towards 2); the
    # midpoint springs with alternating orders (pkmstiff.transforms.segment_spring) must not
    wrenches = []
    for n in levels:
        r = linked(n)
        with pkmstiff.backend("numba"):  # the sweep: linear in n (numpy's dense solves: cubic)
            wrenches.append(r.loaded(r.posture(POINTS[point]),
                                     displacement=[d] * 3 + [0] * 3).wrench)
    diffs = [np.linalg.norm(b - a) for a, b in zip(wrenches, wrenches[1:])]
    ratios = [a / b for a, b in zip(diffs, diffs[1:])]
    assert all(3.0 < q < 5.5 for q in ratios), ratios  # second order: 4, up to higher terms


def test_link_element_errors_name_the_place(tmp_path):
    text = PUU.read_text()
    base = text.replace("      - fixed: {tx: 310.25}                # leg\n      - spring: leg\n",
                        "      - link: LINK\n")
    assert base != text

    def refused(value, *fragments, key):
        path = tmp_path / "robot.yaml"
        path.write_text(base.replace("LINK", value))
        with pytest.raises(RobotFileError) as info:
            pkmstiff.load(path)
        for f in fragments:
            assert f in str(info.value), str(info.value)
        assert info.value.chain == "x" and info.value.element == 5 and info.value.key == key

    refused("nope", "unknown spring", key="link")
    refused("{spring: leg, segments: 0}", "segments must be an integer from 1 to 64 or auto",
            key="link.segments")
    refused("{spring: leg, segments: 2.5}", "segments", key="link.segments")
    refused("{segments: 3}", "needs spring: NAME", key="link")
    refused("{spring: leg, segmnts: 3}", "segmnts", key="link.segmnts")
    matrix = base.replace("  leg:    #", "  rigid: {stiffness: [[1,0,0,0,0,0],[0,1,0,0,0,0],"
                          "[0,0,1,0,0,0],[0,0,0,1,0,0],[0,0,0,0,1,0],[0,0,0,0,0,1]]}\n  leg:    #")
    path = tmp_path / "matrix.yaml"
    path.write_text(matrix.replace("LINK", "rigid"))
    with pytest.raises(RobotFileError, match="cannot be a link: it is given by 'stiffness'"):
        pkmstiff.load(path)


def test_bent_multibeam_cannot_be_a_link(tmp_path):
    data = yaml.safe_load(PUU.read_text())
    data["springs"]["crank"] = {"multibeam": [
        {"beam": data["springs"]["leg"]["beam"]}, {"fixed": {"rz": "90deg"}},
        {"beam": data["springs"]["leg"]["beam"]}]}
    data["chains"][0]["elements"][5:7] = [{"link": "crank"}]
    with pytest.raises(RobotFileError, match="not collinear") as info:
        robot_from_dict(data, source="crank.yaml")
    assert info.value.element == 5


def test_collinear_multibeam_link_equals_its_single_beam():
    data = yaml.safe_load(PUU.read_text())
    leg = data["springs"]["leg"]["beam"]
    half = dict(leg, length=leg["length"] / 2)
    data["springs"]["leg2"] = {"multibeam": [{"beam": half}, {"beam": half}]}
    for c in data["chains"]:
        c["elements"] = list(data["chains"][0]["elements"])
    elements = data["chains"][0]["elements"]
    i = elements.index({"fixed": {"tx": 310.25}})
    split = copy.deepcopy(data)
    for c in split["chains"]:
        c["elements"] = elements[:i] + [{"link": {"spring": "leg2", "segments": 3}}] + \
            elements[i + 2:]
    a, b = robot_from_dict(data), robot_from_dict(split)
    P = [10.0, -20.0, 30.0]
    Ka, Kb = a.stiffness(a.posture(P)).stiffness, b.stiffness(b.posture(P)).stiffness
    Ca, Cb = np.linalg.inv(Ka), np.linalg.inv(Kb)
    assert np.abs(Ca - Cb).max() <= 1e-9 * np.abs(Ca).max()  # as the uniform case above


def test_beam_spring_away_from_its_tip_is_warned(tmp_path):
    text = PUU.read_text()
    middle = text.replace("      - fixed: {tx: 310.25}                # leg\n      - spring: leg\n",
                          "      - fixed: {tx: 155.125}\n      - spring: leg\n"
                          "      - fixed: {tx: 155.125}\n")
    path = tmp_path / "middle.yaml"
    path.write_text(middle)
    with pytest.warns(RobotFileWarning, match="root is 310.25 behind") as record:
        pkmstiff.load(path)
    w = record[0].message
    assert (w.chain, w.element, w.key) == ("x", 6, "spring")
    longer = text.replace("{tx: 310.25}", "{tx: 300.0}")
    path.write_text(longer)
    with pytest.warns(RobotFileWarning, match=r"at \(-300, 0, 0\)"):
        pkmstiff.load(path)
    with warnings.catch_warnings():
        warnings.simplefilter("error", RobotFileWarning)
        for example in sorted(EXAMPLES.glob("*.yaml")):
            if "study" not in example.name:
                pkmstiff.load(example)  # the shipped examples place every beam spring at its tip


def test_cli_prints_the_warning_without_a_traceback(tmp_path, capsys):
    from pkmstiff.cli import main

    path = tmp_path / "longer.yaml"
    path.write_text(PUU.read_text().replace("{tx: 310.25}", "{tx: 300.0}"))
    assert main(["analyze", str(path), "--at", "0", "0", "0"]) == 0
    err = capsys.readouterr().err
    assert "pkmstiff: warning:" in err and "longer.yaml, chain 'x', element 6" in err
    assert "Traceback" not in err and "warnings.warn" not in err


# -- the builder and auto ----------------------------------------------------------------------------
def cantilever(segments, L=500.0, d=10.0):
    """A serial robot: a stiff axial actuator, then a clamped aluminium beam of length L."""
    link = StraightLink([BeamPiece(L, *ALU, sec.circle(d))])
    chain = (ChainBuilder("beam").actuator("tx", 1e9).link("beam", link, segments=segments)
             .build())
    return Robot(name="cantilever", chains=(chain,))


def test_builder_link_names_its_segments_and_rebuilds():
    r = cantilever(3)
    names = [b.name for b in r.chains[0].springs]
    assert names == ["actuator tx", "beam[1]", "beam[2]", "beam[3]"]
    auto = cantilever("auto").chains[0]
    assert auto.elements[1].auto and auto.elements[1].segments == 1
    four = with_link_segments(auto, 4)
    assert four.elements[1].segments == 4 and not four.elements[1].auto
    assert with_link_segments(auto, 4) is four  # built once
    assert [v.label for v in four.variables if v.role != "spring"] == \
        [v.label for v in auto.variables if v.role != "spring"]
    with pytest.raises(InputError, match="segments must be an integer"):
        ChainBuilder("c").link("x", StraightLink([BeamPiece(1.0, *ALU, sec.circle(0.1))]),
                               segments=0)
    with pytest.raises(InputError, match="expected a straight link"):
        ChainBuilder("c").link("x", np.eye(6))


def beam_column_deflection(P, V, L, d):
    """Tip deflection of a cantilever beam-column (closed form), axial force P (> 0 tension),
    lateral tip force V; the length stretched by the axial strain P/EA (the chain's too)."""
    s = sec.circle(d)
    EI, EA = ALU[0] * s.Iz, ALU[0] * s.A
    k, Lp = np.sqrt(abs(P) / EI), L * (1.0 + P / EA)
    if P > 0:
        return V / P * (Lp - np.tanh(k * Lp) / k)
    return V / -P * (np.tan(k * Lp) / k - Lp)


@pytest.mark.parametrize("factor", [2.25, -0.8])
def test_segmented_link_converges_to_the_beam_column(factor):
    # P = factor EI / L^2 in tension (2.25: kL = 1.5) or factor * the buckling load in
    # compression; V small (tip rotation ~1e-4) so that the second-order beam-column theory is
    # exact to ~1e-8 for the geometric nonlinearity left out of it
    L, d = 500.0, 10.0
    EI = ALU[0] * sec.circle(d).Iz
    P = factor * EI / L**2 if factor > 0 else factor * np.pi**2 * EI / (4 * L**2)
    V = 1e-4 * abs(P)
    exact = beam_column_deflection(P, V, L, d)
    errors = {}
    for n in (1, 8, 16, 32):
        r = cantilever(n, L, d)
        with pkmstiff.backend("numba"):  # 32 segments: the sweep (numpy's dense: cubic)
            res = r.loaded(r.posture([L, 0.0, 0.0]), wrench=[P, V, 0, 0, 0, 0], steps=4)
        errors[n] = (res.displacement[1] - exact) / exact
        assert res.stable
    # one lumped spring has no P-delta effect at all: the linear cantilever V L^3 / 3EI
    assert abs(errors[1] * exact + exact - V * L**3 / (3 * EI)) <= 1e-6 * abs(exact)  # solver
    ratios = errors[8] / errors[16], errors[16] / errors[32]
    assert all(3.0 < q < 5.5 for q in ratios), ratios  # second order in 1/n
    # Richardson over (16, 32) removes the 1/n^2 term: what is left must be much smaller than
    # the finest error (the 1/n^4 term is ~(1/32)^2 of the leading one; a quarter is generous)
    r16 = errors[16] * exact + exact
    r32 = errors[32] * exact + exact
    assert abs((4 * r32 - r16) / 3 - exact) <= 0.25 * abs(errors[32] * exact)


def test_segmented_link_buckles_at_the_euler_load_not_before():
    L, d = 500.0, 10.0
    EI = ALU[0] * sec.circle(d).Iz
    P_cr = np.pi**2 * EI / (4 * L**2)
    r = cantilever(16, L, d)
    posture = r.posture([L, 0.0, 0.0])
    with pkmstiff.backend("numba"):  # the sweep (numpy's dense solves: cubic in the segments)
        below = r.loaded(posture, wrench=[-0.95 * P_cr, 1e-4 * P_cr, 0, 0, 0, 0], steps=10)
    assert below.stable
    # 16 segments buckle within O(1/n^2) of the Euler load (second order, as above; 1.001 P_cr
    # measured by bisection, docs/loaded-mode.md), so within (0.95, 1.1) P_cr
    with pytest.raises(InstabilityError) as info, pkmstiff.backend("numba"):
        r.loaded(posture, wrench=[-1.1 * P_cr, 1e-4 * P_cr, 0, 0, 0, 0], steps=10)
    assert info.value.load_factor > 0.9  # not before the Euler load (1/1.1 = 0.91 of the load)


def test_auto_segments_meet_their_tolerance_and_equal_the_fixed_number():
    auto = linked("auto")
    assert auto.chains[0].n_vars == pkmstiff.load(PUU).chains[0].n_vars  # built with one
    posture = auto.posture([POINTS["Q0"], POINTS["Q2"]])
    loads = np.array([[0.5, 0.5, 0.5, 0, 0, 0], [5, 5, 5, 0, 0, 0]])  # one per posture
    res = auto.loaded(posture, displacement=loads)
    disc = res.discretisation
    assert np.all(disc.estimated_error <= disc.tolerance) and disc.tolerance == 1e-3
    assert disc.segments.shape == (2,) and disc.history[-1][0] == disc.segments.max()
    assert disc.segments[0] < disc.segments[1]  # Q2 at 5 mm needs more than Q0 at 0.5 mm
    for i in range(2):
        n = int(disc.segments[i])
        # the file written with that number of segments, from the same unloaded posture (its own
        # IK would differ in the last bits: more, zero, spring ops in the products)
        one = carry_posture(posture, linked(None)).select([i])
        fixed = linked(n)
        again = fixed.loaded(carry_posture(one, fixed), displacement=loads[i])
        assert np.array_equal(res.wrench[i], again.wrench[0])
        assert np.array_equal(res.stiffness[i], again.stiffness[0])
        # and its stability: the accepted level's own (internal stability included)
        assert res.stable[i] == again.stable[0]
        assert res.min_eigenvalue[i] == again.min_eigenvalue[0]
        # the estimate is the change from the level it was compared with, m, over (n/m)^2 - 1
        # (second-order convergence)
        m = int(disc.compared_with[i])
        assert m in (n // 2, n // 4, n // 8)
        half = linked(m)
        # (the first level is solved to FIRST_LEVEL_TOL link_tol: it is only compared with)
        tol = FIRST_LEVEL_TOL * disc.tolerance if m == FIRST_LEVEL else 1e-10  # solve default
        coarse = half.loaded(carry_posture(one, half), displacement=loads[i], tol=tol)
        D = twist_scale(auto.length_scale)  # moments weighed by the length scale, (f, m / L)
        w1, w0 = res.wrench[i] / D, coarse.wrench[0] / D
        dw = np.linalg.norm(w1 - w0) / np.linalg.norm(w1)
        # the wrench change is part of the estimate (1e-9: the same numbers, divided in another
        # order)
        assert disc.estimated_error[i] >= dw / ((n / m) ** 2 - 1) * (1 - 1e-9)
        # a posture's result does not depend on the batch: alone, the same bits
        alone = auto.loaded(auto.posture([POINTS["Q0"], POINTS["Q2"]][i]),
                            displacement=loads[i])
        assert np.array_equal(alone.wrench, res.wrench[i])
        assert int(alone.discretisation.segments) == n
        # the chain's variables are those of the user's chain: its forward kinematics at them
        # is the segmented chain's deformed tool pose
        from pkmstiff.kinematics import forward

        for c, fc in zip(res.chains, again.chains):
            assert c.chain is auto.chains[res.chains.index(c)]
            T = forward(c.chain, c.variables[i:i + 1]).matrix[0]
            Tf = forward(fc.chain, fc.variables[:1]).matrix[0]
            # compositions of ~2n small rotations: round-off of 4x4 products at 600 mm
            assert np.allclose(T, Tf, rtol=0, atol=1e3 * EPS * 700)
    # unloaded results are those of the lumped file
    lumped = linked(None)  # the same file with one segment per link
    assert np.array_equal(lumped.stiffness(lumped.posture(POINTS["Q1"])).stiffness,
                          auto.stiffness(auto.posture(POINTS["Q1"])).stiffness)


def test_auto_reports_when_it_cannot_converge():
    auto = linked("auto")
    with (pytest.raises(ConvergenceError, match="did not converge to link_tol = 1e-08") as info,
          pkmstiff.backend("numba")):  # up to 32 segments: the sweep (numpy's dense: cubic)
        auto.loaded(auto.posture(POINTS["Q2"]), displacement=[2, 2, 2, 0, 0, 0], link_tol=1e-8)
    assert "estimated relative errors by segments" in str(info.value)
    assert list(info.value.indices) == [0]
    with pytest.raises(InputError, match="link_tol"):
        auto.loaded(auto.posture(POINTS["Q2"]), displacement=[2, 2, 2, 0, 0, 0], link_tol=0.5)


def test_false_buckling_of_the_lumped_model_names_the_chain_and_auto_removes_it():
    lumped = pkmstiff.load(PUU)
    posture = lumped.posture(POINTS["Q0"])
    dual = lumped.loaded(posture, displacement=[5, 5, 5, 0, 0, 0])
    assert not dual.stable  # the lumped model's artefact (issue 13)
    with pytest.raises(InstabilityError) as info:
        lumped.loaded(posture, wrench=dual.wrench, steps=10)
    err = info.value
    assert err.chain in ("x", "y", "z") and err.eigenvalue < 0
    assert f"chain {err.chain!r} is internally unstable" in str(err)
    assert "load factor" in str(err) and "posture index 0" in str(err)
    auto = linked("auto")
    with pkmstiff.backend("numba"):  # segmented chains: the sweep (numpy's dense: cubic)
        res = auto.loaded(auto.posture(POINTS["Q0"]), wrench=dual.wrench, steps=4)
    assert res.stable and int(res.discretisation.segments) >= 2


def test_cli_reports_the_chosen_segments(capsys):
    import json

    from pkmstiff.cli import main

    path = str(EXAMPLES / "orthoglide_3puu_links.yaml")
    args = ["analyze", path, "--at", "0", "0", "0", "--displacement", "0.5", "0.5", "0.5", "0",
            "0", "0"]
    assert main(args + ["--json"]) == 0
    doc = json.loads(capsys.readouterr().out)
    seg = doc["loaded"]["link_segments"]
    assert seg["tolerance"] == 1e-3 and seg["estimated_error"] <= 1e-3
    assert seg["history"][-1][0] == seg["segments"]
    # the unloaded document is the lumped file's
    assert main(["analyze", str(PUU), "--at", "0", "0", "0", "--json"]) == 0
    lumped = json.loads(capsys.readouterr().out)
    K, K0 = np.array(doc["stiffness"]), np.array(lumped["stiffness"])
    # the same structure; the files multiply one constant in another order: round-off through
    # IK and eq. 9 (condition ~1e4 of the scaled stiffness)
    assert np.abs(K - K0).max() <= 1e6 * EPS * np.abs(K0).max()
    assert main(args + ["--link-tol", "1e-4"]) == 0
    text = capsys.readouterr().out
    assert "segments: auto ->" in text and "tolerance 0.0001" in text
    assert main(args + ["--link-tol", "0.5"]) == 2
    assert "link_tol" in capsys.readouterr().err


def test_prpar_feet_as_auto_links():
    # the 3-PRPaR's feet are beams and can be links; its parallelogram bars are not discretised
    prpar = EXAMPLES / "orthoglide_3prpar.yaml"
    lumped, auto = pkmstiff.load(prpar), linked("auto", path=prpar)
    assert [e.kind for e in auto.chains[0].elements].count("link") == 1
    C0 = np.linalg.inv(lumped.stiffness(lumped.posture(POINTS["Q2"])).stiffness)
    C = np.linalg.inv(auto.stiffness(auto.posture(POINTS["Q2"])).stiffness)
    assert np.abs(C - C0).max() <= 1e-9 * np.abs(C0).max()  # as for the 3-PUU above
    res = auto.loaded(auto.posture(POINTS["Q2"]), displacement=[0.5, 0.5, 0.5, 0, 0, 0])
    assert res.stable and np.all(res.discretisation.estimated_error <= 1e-3)


def test_auto_with_a_prescribed_wrench_per_posture_and_its_curve():
    auto = linked("auto")
    W = np.array([[6000.0, 6000.0, 6000.0, 0, 0, 0], [2000.0, 2000.0, 2000.0, 0, 0, 0]])
    posture = auto.posture([POINTS["Q0"], POINTS["Q2"]])
    res = auto.loaded(posture, wrench=W, steps=3)
    assert res.displacement.shape == (2, 6) and len(res.curve) == 3
    assert all(s.wrench.shape == (2, 6) and s.stable.shape == (2,) for s in res.curve)
    # the displacement reproduces the wrench: the solver's tolerance is 1e-10 of the wrench (its
    # moments are 0: absolute to the force's size)
    assert np.allclose(res.wrench, W, rtol=0, atol=1e-8 * np.abs(W).max())
    for i in range(2):
        alone = auto.loaded(posture.select([i]), wrench=W[i], steps=3)
        assert np.array_equal(alone.displacement[0], res.displacement[i])
        assert np.array_equal(alone.curve[1].displacement[0], res.curve[1].displacement[i])
        assert int(alone.discretisation.segments[0]) == int(res.discretisation.segments[i])


@pytest.mark.slow
def test_auto_stops_when_the_model_itself_fails():
    # a model the loaded solve cannot handle (an aluminium of E = 7e-26 N/mm^2 and a rigid offset
    # of 1e-10 mm: the equilibrium cannot be found for any discretisation): auto gives the
    # solve's own error after two failed levels, not after refining to 32 segments
    data = copy.deepcopy(read_robot_dict(EXAMPLES / "orthoglide_3puu_links.yaml"))
    data["materials"]["aluminium"]["E"] = 7e-26
    for c in data["chains"][:2]:
        for e in c["elements"]:
            if e.get("fixed") == [{"rz": "180deg"}, {"tz": -80.0}]:
                e["fixed"] = [{"rz": "180deg"}, {"tz": -8e-11}]
    robot = robot_from_dict(data)
    with pytest.raises(ConvergenceError, match="fails with 2 and 4 segments per link: load "
                                               "stepping stalled") as info:
        robot.loaded(robot.posture([10.0, -20.0, 15.0]), wrench=[20.0, -10.0, 5.0, 0, 0, 0])
    assert list(info.value.indices) == [0]
