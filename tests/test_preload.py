"""Preloaded springs and elastic assembly (issue 16), against independent truth: the closed form of
a pretensioned string, finite differences of the loaded solve's wrench and of the total spring
energy for the tangent stiffness, a minimum of the spring energy found by scipy from the forward
kinematics alone for the elastic assembly, and its linear limit (two arms holding one tool)."""

from __future__ import annotations

import copy
import warnings

import numpy as np
import pytest
from scipy.optimize import minimize
from scipy.spatial.transform import Rotation

import pkmstiff
from pkmstiff import ChainBuilder, Robot
from pkmstiff.errors import InputError, InstabilityError
from pkmstiff.kinematics import forward
from pkmstiff import PreloadError

EPS = np.finfo(float).eps


def T(t=(0, 0, 0), rv=(0, 0, 0)):
    M = np.eye(4)
    M[:3, :3] = Rotation.from_rotvec(rv).as_matrix()
    M[:3, 3] = t
    return M


def string(tension, k=1.0e4, L=500.0, right=None):
    """Two legs along x from bases at (-L, 0, 0) and (L, 0, 0) to the tool at the origin: each a
    U joint, a prismatic actuator of stiffness k with ``preload`` (the right one ``right``,
    default the same) and an S joint at the tool."""
    chains = []
    for name, base, p in (("left", T([-L, 0, 0]), tension),
                          ("right", T([L, 0, 0], [0, 0, np.pi]), tension if right is None else right)):
        chains.append(ChainBuilder(name, base=base).passive(["rz", "ry"])
                      .actuator("tx", k, initial=L, preload=p).passive(["rx", "ry", "rz"]).build())
    return Robot(name="string", chains=tuple(chains))


# -- the pretensioned string (closed form) ----------------------------------------------------------

@pytest.mark.parametrize("tension", [100.0, 2.5])
def test_pretensioned_string_has_the_stiffness_of_a_string(tension):
    k, L = 1.0e4, 500.0
    robot = string(tension, k, L)
    posture = robot.posture([0.0, 0.0, 0.0])
    K = robot.stiffness(posture)
    Kt = K.stiffness[:3, :3]
    # closed form diag(2k, 2T/L, 2T/L); eq. 21 sums the two legs' springs and geometric stiffness
    # to round-off: ~10 eps of the largest entry (2k)
    np.testing.assert_allclose(Kt, np.diag([2 * k, 2 * tension / L, 2 * tension / L]), rtol=0,
                               atol=1e3 * EPS * 2 * k)
    # the platform turns freely on the spherical joints: three free rotations, reported as such
    assert int(K.rank) == 3 and bool(K.singular)
    np.testing.assert_allclose(np.abs(K.unconstrained[0][:, 3:]), np.eye(3), atol=1e-9)
    # the internal forces: the left leg pulled with T toward its base, the right one the same way
    left, right = posture.internal
    np.testing.assert_allclose(left[0], [tension, 0, 0, 0, 0, 0], atol=1e-9 * max(tension, 1))
    np.testing.assert_allclose(right[0], [-tension, 0, 0, 0, 0, 0], atol=1e-9 * max(tension, 1))
    # the actuators set L - T/k, the springs deflected by T/k: the tool where asked
    chain = robot.chains[0]
    x = posture.variables[0][0]
    np.testing.assert_allclose(x[chain.actuated], L - tension / k, rtol=0, atol=1e-9)
    np.testing.assert_allclose(x[chain.theta], tension / k, rtol=1e-12)


def test_string_without_tension_is_singular_as_today():
    robot = string(None)
    posture = robot.posture([0.0, 0.0, 0.0])
    assert posture.internal is None
    K = robot.stiffness(posture)
    assert int(K.rank) == 1     # only along the string: no transverse stiffness at all
    # eq. 9 at rest: the legs' rotations carry no force (round-off of 1e4 N/mm: ~1e-12 at most)
    np.testing.assert_allclose(K.stiffness[1:3, 1:3], 0.0, atol=1e3 * EPS * 1e4)


def test_a_compressed_string_buckles():
    robot = string(-100.0)
    with pytest.raises(InstabilityError, match="unstable") as info:
        robot.posture([0.0, 0.0, 0.0])
    assert info.value.eigenvalue < 0
    marked = robot.posture([0.0, 0.0, 0.0], on_unstable="mark")
    np.testing.assert_allclose(np.diag(robot.stiffness(marked).stiffness)[1:3], -2 * 100.0 / 500.0,
                               rtol=1e-9)


def test_preloads_that_cannot_balance_are_an_error():
    with pytest.raises(PreloadError, match="cannot be in equilibrium together"):
        string(100.0, right=50.0).posture([0.0, 0.0, 0.0])


def test_the_robot_file_reads_preloads(tmp_path):
    path = tmp_path / "string.yaml"
    path.write_text("""format: pkmstiff/1
name: string
chains:
  - name: left
    base: {tx: -500}
    elements:
      - passive: [rz, ry]
      - {actuator: tx, stiffness: 1.0e+4, initial: 500, preload: 100}
      - passive: [rx, ry, rz]
  - name: right
    base: [{tx: 500}, {rz: 180deg}]
    elements:
      - passive: [rz, ry]
      - {actuator: tx, stiffness: 1.0e+4, initial: 500, preload: 100}
      - passive: [rx, ry, rz]
""")
    robot = pkmstiff.load(path)
    K = robot.stiffness(robot.posture([0.0, 0.0, 0.0])).stiffness
    np.testing.assert_allclose(np.diag(K)[:3], [2e4, 0.4, 0.4], rtol=1e-12)
    bad = path.read_text().replace("preload: 100}", "preload: [1, 2]}", 1)
    path.write_text(bad)
    with pytest.raises(pkmstiff.RobotFileError, match="preload"):
        pkmstiff.load(path)


def test_builder_refuses_bad_preloads():
    for bad in ([1, 2], float("nan"), "x"):
        with pytest.raises(InputError, match="preload"):
            ChainBuilder("c").actuator("tx", 1e4, preload=bad)
    with pytest.raises(InputError, match="six finite"):
        ChainBuilder("c").spring("s", np.eye(6), preload=[1, 2, 3])


# -- a robot whose internal forces the preloads only partly fix ------------------------------------

def arm(name, base, ks, err=(0, 0, 0), link=None, preload=None):
    """A 6R arm from ``base``; ``link`` a 6x6 spring in its forearm; ``preload`` on its first
    actuator; ``err`` an error of its tool offset (length unit)."""
    b = ChainBuilder(name, base=T(base))
    b.actuator("rz", ks[0], preload=preload).fixed(T([0, 0, 200])).actuator("ry", ks[1])
    b.fixed(T([300, 0, 0])).actuator("ry", ks[2], initial=0.5).fixed(T([125, 0, 0]))
    if link is not None:
        b.spring("forearm", link)
    b.fixed(T([125, 0, 0])).actuator("rx", ks[3]).actuator("ry", ks[4]).actuator("rz", ks[5])
    return b.fixed(T(np.add([50, 0, 0], err))).build()


KS_A, KS_B = [5e7, 4e7, 3e7, 1e7, 1e7, 1e7], [3e7, 3e7, 2e7, 8e6, 8e6, 8e6]
LINK = np.diag([2e5, 5e4, 5e4, 3e7, 8e7, 8e7])


def two_arms(err=(0, 0, 0), preload=None, link=None):
    return Robot(name="two arms", chains=(
        arm("a", (0, 0, 0), KS_A, link=link, preload=preload),
        arm("b", (0, 0, 0), KS_B, err=err, link=link)))


def spring_energy(result) -> float:
    return sum(0.5 * float(c.variables[0][c.chain.theta] @ c.chain.spring_stiffness
                           @ c.variables[0][c.chain.theta]) for c in result.chains)


def test_preloaded_tangent_stiffness_is_the_derivative_of_the_wrench_and_the_energy_hessian():
    robot = two_arms(preload=2.0e4, link=LINK)
    posture = robot.posture([450.0, 100.0, 300.0])
    assert np.abs(posture.internal[0]).max() > 1.0    # a preload that shows
    K = robot.stiffness(posture).stiffness
    h = 1e-3
    K_fd = np.empty((6, 6))

    def at(d):
        return robot.loaded(posture, displacement=d)

    for j in range(6):
        e = np.zeros(6)
        e[j] = h
        K_fd[:, j] = (at(e).wrench - at(-e).wrench) / (2 * h)
    # central differences: truncation (h / L)^2 ~ 1e-11 relative, the solves' 1e-10 over 2h
    assert np.abs(K - K_fd).max() <= 1e-5 * np.abs(K).max()
    # the total spring energy's Hessian in the platform twist: its first derivative (the sum of
    # the chains' wrenches) is zero at the preloaded state, so the second is the same in any
    # coordinates: the symmetric part of K
    H = np.empty((6, 6))
    for i in range(6):
        for j in range(6):
            def d(si, sj):
                v = np.zeros(6)
                v[i] += si * h
                v[j] += sj * h
                return spring_energy(at(v))
            H[i, j] = (d(1, 1) - d(1, -1) - d(-1, 1) + d(-1, -1)) / (4 * h * h)
    # second differences of an energy ~1e4 N mm with h = 1e-3: round-off eps E / h^2 ~ 1e-6,
    # truncation ~ h^2 E'''' ~ 1e-6 of K's entries
    assert np.abs(H - 0.5 * (K + K.T)).max() <= 1e-4 * np.abs(K).max()


# -- elastic assembly -------------------------------------------------------------------------------

def _angles_of(robot, position):
    single = Robot(name="a", chains=(robot.chains[0],))
    po = single.posture(position)
    qa = po.variables[0][0, robot.chains[0].actuated]
    return np.concatenate([qa, qa])


def independent_assembly(robot, q):
    """The platform pose minimising the springs' energy, each chain's springs solved from its
    closure at that pose by Newton on its forward kinematics (finite-difference Jacobian): no use
    of the loaded solver. Returns the pose twist (translation, rotation vector) and energy."""
    L = robot.length_scale
    chains = robot.chains
    x0 = []
    off = 0
    for c in chains:
        x = np.zeros(c.n_vars)
        x[c.actuated] = q[off:off + len(c.actuated)]
        off += len(c.actuated)
        x0.append(x)
    f0 = forward(chains[0], x0[0][None])
    p0, R0 = f0.position[0], f0.rotation[0]

    def close(c, x, p, R):
        th = x.copy()
        for _ in range(30):
            f = forward(c, th[None])
            e = np.concatenate([p - f.position[0],
                                Rotation.from_matrix(R @ f.rotation[0].T).as_rotvec()])
            if np.abs(e).max() < 1e-13 * L:
                break
            J = np.empty((6, len(c.theta)))
            for k, v in enumerate(c.theta):
                d = th.copy()
                d[v] += 1e-7
                fd = forward(c, d[None])
                J[:, k] = np.concatenate([(fd.position[0] - f.position[0]),
                                          Rotation.from_matrix(fd.rotation[0] @ f.rotation[0].T)
                                          .as_rotvec()]) / 1e-7
            th[c.theta] += np.linalg.lstsq(J, e, rcond=None)[0]
        return th

    def energy(z):
        p = p0 + z[:3]
        R = Rotation.from_rotvec(z[3:] / L).as_matrix() @ R0
        total = 0.0
        for c, x in zip(chains, x0):
            th = close(c, x, p, R)[c.theta]
            total += 0.5 * th @ c.spring_stiffness @ th
        return total

    best = minimize(energy, np.zeros(6), method="Nelder-Mead",
                    options={"xatol": 1e-9, "fatol": 1e-14, "maxiter": 20000, "maxfev": 40000})
    z = best.x
    return p0 + z[:3], Rotation.from_rotvec(z[3:] / L).as_matrix() @ R0, best.fun


def test_elastic_assembly_is_the_minimum_of_the_spring_energy():
    robot = two_arms(err=(0.1, -0.05, 0.03))
    q = _angles_of(robot, [450.0, 100.0, 300.0])
    with pytest.raises(pkmstiff.ConvergenceError):
        robot.posture(actuated=q, assembly="rigid")         # the rigid model does not close
    assembled = robot.posture(actuated=q)
    W = assembled.internal
    np.testing.assert_allclose(W[0] + W[1], 0.0, atol=1e-9 * np.abs(W[0]).max())
    p, R, energy = independent_assembly(robot, q)
    # Nelder-Mead stops within ~1e-9 (xatol) of the minimum in its scaled pose (lengths, and
    # rotations times L); the energy's curvature makes that ~1e-8 mm in position
    np.testing.assert_allclose(assembled.position[0], p, rtol=0, atol=1e-5)
    loaded_energy = sum(0.5 * x[0, c.theta] @ c.spring_stiffness @ x[0, c.theta]
                        for c, x in zip(robot.chains, assembled.variables))
    np.testing.assert_allclose(loaded_energy, energy, rtol=1e-6)


def test_elastic_assembly_linear_limit_and_the_rigid_limit():
    """Two arms of Cartesian stiffnesses K_a, K_b whose rigid tool poses differ by a small e:
    the assembled pose is t_a + (K_a + K_b)^-1 K_b e and the assembly wrench K_a (t - t_a); as
    the error goes to zero, the rigid posture and no internal force."""
    exact = two_arms()
    q = _angles_of(exact, [450.0, 100.0, 300.0])
    ta = exact.posture(actuated=q)
    Ka = pkmstiff.Robot(name="a", chains=(exact.chains[0],))
    Kb = pkmstiff.Robot(name="b", chains=(exact.chains[1],))
    pa = Ka.posture(actuated=q[:6])
    Kam, Kbm = Ka.stiffness(pa).stiffness, Kb.stiffness(Kb.posture(actuated=q[6:])).stiffness
    sizes = []
    for scale in (1e-3, 1e-4):
        err = np.array([0.1, -0.05, 0.03]) * scale * 100
        robot = two_arms(err=tuple(err))
        tb = forward(robot.chains[1], ta.variables[1])    # chain b's rigid tool, with its error
        e = np.concatenate([tb.position[0] - pa.position[0], np.zeros(3)])
        t_lin = np.linalg.solve(Kam + Kbm, Kbm @ e)
        assembled = robot.posture(actuated=q)
        dt = assembled.position[0] - pa.position[0]
        # second-order terms ~ |e| / L relative (|e| ~ 1e-2 mm, L ~ 1e3 mm): 1e-5
        np.testing.assert_allclose(dt, t_lin[:3], rtol=0, atol=1e-4 * np.abs(t_lin).max() + 1e-12)
        sizes.append(np.abs(assembled.internal[0]).max())
    assert 8 < sizes[0] / sizes[1] < 12          # the assembly wrench is linear in the error
    rigid = two_arms().posture(actuated=q)
    assert rigid.internal is None


def test_a_3puu_leg_too_long_assembles_without_internal_force():
    """The 3-PUU's legs (prismatic, two U joints) are 5-dof chains that constrain one direction
    each: a leg 0.1 mm too long is taken up by the platform's position, with no internal force
    (the minimum of the spring energy is zero: the rigid model closes)."""
    from pkmstiff.robotfile import read_robot_dict, robot_from_dict

    data = read_robot_dict("examples/orthoglide_3puu.yaml")
    nominal = robot_from_dict(copy.deepcopy(data), "examples/orthoglide_3puu.yaml")
    po = nominal.posture([10.0, -20.0, 30.0])
    q = np.concatenate([np.atleast_1d(po.actuated(c.name)) for c in nominal.chains])
    d = copy.deepcopy(data)
    els = copy.deepcopy(d["chains"][0]["elements"])
    els[8] = {"fixed": {"tx": 25.4316 + 0.1}}       # the platform end of leg x: 0.1 mm longer
    d["chains"][0]["elements"] = els
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        longer = robot_from_dict(d, "examples/orthoglide_3puu.yaml")
    assembled = longer.posture(actuated=q)
    assert assembled.internal is None                # rigid: the chains close
    shift = assembled.position[0] - po.position[0]
    assert 0.09 < np.linalg.norm(shift) < 0.11        # the platform moved by about the error
    # independently: the pose where every chain of the longer robot closes with its actuator
    # at q and its springs at rest (zero energy), by scipy's least squares over the platform
    # pose and the passive joints on the forward kinematics alone
    from scipy.optimize import least_squares

    chains, L = longer.chains, longer.length_scale
    npass = [len(c.passive) for c in chains]

    def misses(z):
        p, R = z[:3], Rotation.from_rotvec(z[3:6] / L).as_matrix()
        out, off, a = [], 6, 0
        for c, k in zip(chains, npass):
            x = np.zeros(c.n_vars)
            x[c.actuated] = q[a:a + len(c.actuated)]
            x[c.passive] = z[off:off + k]
            a, off = a + len(c.actuated), off + k
            f = forward(c, x[None])
            out.append(p - f.position[0])
            out.append(L * Rotation.from_matrix(R @ f.rotation[0].T).as_rotvec())
        return np.concatenate(out)

    z0 = np.concatenate([po.position[0], np.zeros(3)] + [
        np.asarray(po.passive(c.name), dtype=float).ravel() for c in nominal.chains])
    best = least_squares(misses, z0, xtol=1e-15, ftol=1e-15, gtol=1e-15)  # as far as it goes
    assert np.abs(best.fun).max() < 1e-9 * L          # the rigid chains close: zero energy
    # both solve the same closure to ~1e-10 L: the poses agree to that (0.07 um here)
    np.testing.assert_allclose(assembled.position[0], best.x[:3], rtol=0, atol=1e-9 * L)  # 10x IK


def test_perturbed_geometry_is_reproducible_and_per_chain():
    from pkmstiff.robotdict import perturb_geometry
    from pkmstiff.robotfile import read_robot_dict, robot_from_dict

    data = read_robot_dict("examples/orthoglide_3puu.yaml")
    before = copy.deepcopy(data)
    a = perturb_geometry(data, translation=0.01, rotation=1e-4, seed=3)
    b = perturb_geometry(data, translation=0.01, rotation=1e-4, seed=3)
    c = perturb_geometry(data, translation=0.01, rotation=1e-4, seed=4)
    assert a == b and a != c and data == before       # reproducible; the input unchanged
    x, y = a["chains"][0]["elements"], a["chains"][1]["elements"]
    assert x is not y and x != y                      # the aliased legs got their own errors
    errors = [e["fixed"][-6:] for e in x if "fixed" in e]
    assert len(errors) == 4
    for six in errors:
        assert all(abs(v) <= (0.01 if k[0] == "t" else 1e-4) for d in six for k, v in d.items())
    exact = perturb_geometry(data, given={(0, 8): [0.1, 0, 0, 0, 0, 0]})
    assert exact["chains"][0]["elements"][8]["fixed"][-6] == {"tx": 0.1}
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")               # beam springs after a perturbed transform
        robot = robot_from_dict(a, "examples/orthoglide_3puu.yaml")
        nominal = robot_from_dict(before, "examples/orthoglide_3puu.yaml")
    po = nominal.posture([10.0, -20.0, 30.0])
    q = np.concatenate([np.atleast_1d(po.actuated(ch.name)) for ch in nominal.chains])
    moved = robot.posture(actuated=q)                 # its errors: the platform a little off
    shift = np.linalg.norm(moved.position - po.position)
    assert 0 < shift < 0.1 and np.abs(moved.rotation).max() > 0
    with pytest.raises(pkmstiff.ModelError, match="no fixed element"):
        perturb_geometry(data, given={(0, 0): [0] * 6})


@pytest.mark.parametrize("d", [1.0, 5.0])
def test_the_loaded_mode_starts_from_the_preloaded_state(d):
    """The string pulled sideways by d: each leg stretches to sqrt(L^2 + d^2), its tension grows
    by k (sqrt(L^2 + d^2) - L), and the transverse force is 2 T' d / sqrt(L^2 + d^2), exactly."""
    k, L, T0 = 1.0e4, 500.0, 100.0
    robot = string(T0, k, L)
    res = robot.loaded(robot.posture([0.0, 0.0, 0.0]), displacement=[0.0, d, 0.0, 0, 0, 0])
    length = np.hypot(L, d)
    tension = T0 + k * (length - L)
    expected = [0.0, 2 * tension * d / length, 0.0]
    # the equilibrium to its tolerance (1e-10 of the wrench), the closed form exact
    np.testing.assert_allclose(res.wrench[:3], expected, rtol=0, atol=1e-8 * tension)


def test_preloads_whose_deformations_cannot_fit_are_an_error():
    """Two elastic bars in line between fixed bases, each with a preloaded 1-dof spring and no
    joint: their forces balance (statics), but the free springs' deformations under them would
    move the platform, which changes the preloaded springs' deflections: no state carries the
    prescribed preloads (the PreloadError of the misfit, naming them)."""
    L, k, P = 500.0, 1e4, 100.0
    K = np.diag([1e4, 1e3, 1e3, 1e8, 1e8, 1e8])

    def bar(name, base, tool):
        return (ChainBuilder(name, base=base).spring1("tx", stiffness=k, preload=P)
                .fixed(T([L - P / k, 0, 0])).spring("s", K).build(tool=tool))

    robot = Robot(name="two preloaded bars",
                  chains=(bar("a", T([-L, 0, 0]), None), bar("b", T([L, 0, 0], [0, 0, np.pi]),
                                                            T(rv=[0, 0, np.pi]))))
    with pytest.raises(PreloadError, match="do not fit together.*spring1 tx"):
        robot.posture([0.0, 0.0, 0.0])
