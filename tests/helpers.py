"""Shared test helpers: independent reference kinematics, finite differences, random chains.

Everything here is built from numpy/scipy and the library's *model* (ChainBuilder, Chain data), never
from the code under test (kinematics, posture, stiffness), so that tests compare the library against
an independent truth:

* :func:`ref_elementary`, :func:`fk_reference` -- forward kinematics as a plain product of 4x4
  matrices (rotations from ``scipy.spatial.transform.Rotation``), not the library's column updates.
* :func:`fd_twist`, :func:`fd_jacobian` -- central finite differences of a pose path / of a chain's
  forward kinematics: twist = ((p+ - p-)/2h, log(R+ R-^T)/2h), world frame, at the moving point.
* random rigid transforms, SPD matrices and random chains built with :class:`ChainBuilder`, plus
  hypothesis strategies drawing a chain's element sequence and a numpy seed.
"""

from __future__ import annotations

import os
from dataclasses import replace
from pathlib import Path

import numpy as np
from hypothesis import HealthCheck, settings
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation

from pkmstiff.model import ChainBuilder
from pkmstiff.robot import Robot

ROOT = Path(__file__).resolve().parent.parent
EXAMPLES = ROOT / "examples"
AXES = ("tx", "ty", "tz", "rx", "ry", "rz")

#: moderate hypothesis settings for the whole suite (fast on 2 cores, no example database on disk);
#: set PKMSTIFF_HYPOTHESIS_EXAMPLES to search harder
HYPOTHESIS = settings(max_examples=int(os.environ.get("PKMSTIFF_HYPOTHESIS_EXAMPLES", "50")),
                      deadline=None, database=None,
                      suppress_health_check=[HealthCheck.too_slow])


# -- tolerances ------------------------------------------------------------------------------------
# Every tolerance of the suite bounds an error instead of recording what one machine produced:
#  * round-off: a float64 result with condition number `cond` (relative change of the result per
#    relative change of its data) is off by about cond * EPS per stage that computes it; BLAS and
#    SIMD kernels (blocking, FMA, summation order, threads) change which last bits are lost, not how
#    many, so a tolerance of `factor * cond * EPS` with a factor for the number of stages holds on
#    any CPU;
#  * a finite difference with step h: truncation ~ h^2 |f'''| / 6 (central) plus cancellation
#    ~ EPS |f| / h;
#  * an iterative solver: its stated stopping tolerance (or its reported residual) times the
#    sensitivity of the checked quantity to it.
# A comment next to each tolerance says which, with the numbers.

#: float64 machine epsilon (2.2e-16), the unit of every round-off tolerance
EPS = float(np.finfo(float).eps)


def eps_tol(cond: float = 1.0, factor: float = 100.0) -> float:
    """Relative round-off tolerance ``factor * cond * EPS`` of a float64 result with condition
    number ``cond``. ``factor`` counts the rounding errors that accumulate along the computation (a
    few per stage: a product, a solve, an SVD, a sum of n terms); 100 suits a short pipeline of
    well-posed small stages. ``cond`` may be an array (one tolerance per entry)."""
    tol = factor * np.asarray(cond, dtype=float) * EPS
    return float(tol) if tol.ndim == 0 else tol


# -- reference kinematics ---------------------------------------------------------------------------
def ref_elementary(axis: int, value: float) -> np.ndarray:
    """4x4 elementary transform along/about local axis 0..5 (tx..rz), via scipy for rotations."""
    T = np.eye(4)
    if axis < 3:
        T[axis, 3] = value
    else:
        rv = np.zeros(3)
        rv[axis - 3] = value
        T[:3, :3] = Rotation.from_rotvec(rv).as_matrix()
    return T


def rigid(R=None, p=None) -> np.ndarray:
    """4x4 transform from a rotation matrix and a translation (either may be None)."""
    T = np.eye(4)
    if R is not None:
        T[:3, :3] = R
    if p is not None:
        T[:3, 3] = p
    return T


def fk_reference(chain, x) -> np.ndarray:
    """Tool frames (N, 4, 4) of ``chain`` at variables x (N, n_vars) or (n_vars,):
    T = C_0 E_1(s_1) C_1 ... E_n(s_n) C_n with s = P x, as a plain matrix product."""
    x = np.atleast_2d(np.asarray(x, dtype=float))
    out = np.empty((len(x), 4, 4))
    for n, xv in enumerate(x):
        s = chain.incidence @ xv
        T = chain.constants[0].copy()
        for k, a in enumerate(chain.op_axes):
            T = T @ ref_elementary(int(a), s[k]) @ chain.constants[k + 1]
        out[n] = T
    return out


def rotation_log(R) -> np.ndarray:
    """Rotation vector(s) of rotation matrices, via scipy."""
    R = np.asarray(R, dtype=float)
    return Rotation.from_matrix(R.reshape(-1, 3, 3)).as_rotvec().reshape(R.shape[:-2] + (3,))


def fd_twist(pose_fn, h: float = 1e-6) -> np.ndarray:
    """Central-difference twist (6,) of a pose path at parameter 0.

    ``pose_fn(d)`` returns (position (3,), rotation (3, 3)) at parameter offset d. The twist is
    ((p+ - p-)/2h, log(R+ R-^T)/2h): velocity of the moving point and angular velocity, both in the
    fixed (world) frame.
    """
    p_plus, R_plus = pose_fn(h)
    p_minus, R_minus = pose_fn(-h)
    return np.concatenate([(np.asarray(p_plus) - p_minus) / (2 * h),
                           rotation_log(R_plus @ np.asarray(R_minus).T) / (2 * h)])


def fd_jacobian(chain, x, h: float = 1e-6, fk=None) -> np.ndarray:
    """Finite-difference geometric Jacobian (6, n_vars) of a chain at one variable vector x.

    ``fk(chain, x)`` gives tool frames (N, 4, 4); default :func:`fk_reference`.
    """
    fk = fk or fk_reference
    x = np.asarray(x, dtype=float)
    J = np.empty((6, len(x)))
    for v in range(len(x)):
        def pose(d, v=v):
            xv = x.copy()
            xv[v] += d
            T = fk(chain, xv)[0]
            return T[:3, 3], T[:3, :3]
        J[:, v] = fd_twist(pose, h)
    return J


def twist_scale(L: float) -> np.ndarray:
    """(1, 1, 1, L, L, L): scaled twist (v, L w) and wrench (f, m / L)."""
    return np.array([1.0, 1.0, 1.0, L, L, L])


def scaled_stiffness(K, L: float) -> np.ndarray:
    """K in unit-free coordinates: twists (v, L w) and wrenches (f, m/L)."""
    d = twist_scale(L)
    return np.asarray(K) / np.outer(d, d)


def assert_stiffness_close(K, K_ref, L: float, rtol: float = 1e-8):
    """Compare two (..., 6, 6) stiffness matrices entrywise in scaled coordinates, with an absolute
    tolerance relative to the largest entry (so round-off in near-zero entries is accepted).

    Normwise, because round-off and solver errors of a stiffness are normwise (EPS cond |K|, not
    EPS |K_ij|): an entry that vanishes by symmetry carries the same absolute error as the largest.
    ``rtol`` is the caller's derived bound (stated at each call); the default 1e-8 is only used
    where round-off of a well-conditioned 6x6 pipeline (~ 1e-13) leaves ample room."""
    A, B = scaled_stiffness(K, L), scaled_stiffness(K_ref, L)
    atol = rtol * np.max(np.abs(B))
    np.testing.assert_allclose(A, B, rtol=rtol, atol=atol)


def numerical_rank(K, L: float, rtol: float = 1e-8) -> int:
    """Rank of a symmetric stiffness matrix from its scaled eigenvalues.

    Round-off leaves the zero eigenvalues at ~ EPS cond |K| (measured <= 4e-15 |K| for the chains
    of the suite) and the nonzero ones of the test chains are far above (>= 7e-3 |K| over the
    random draws): the default threshold 1e-8 sits in that gap on any CPU."""
    ev = np.linalg.eigvalsh(scaled_stiffness(K, L))
    return int(np.sum(ev > rtol * np.max(np.abs(ev))))


def angle_between_lines(u, v) -> float:
    """Angle (rad) between the lines spanned by two vectors (sign ignored), accurate to ~EPS.

    Computed as 2 arcsin(|u - s v| / 2) for the unit vectors (s = sign(u . v)), not arccos(|u . v|):
    arccos cannot resolve angles below sqrt(2 EPS) = 2.1e-8 (a cosine one or two ulps below 1 reads
    as 1.5e-8 or 2.1e-8, and one that rounds to 1 as exactly 0), so a small tolerance on it tests
    how the last bit of the cosine rounds on this CPU, not the angle.
    """
    u, v = np.asarray(u, float), np.asarray(v, float)
    u, v = u / np.linalg.norm(u), v / np.linalg.norm(v)
    s = 1.0 if u @ v >= 0 else -1.0
    return float(2.0 * np.arcsin(min(1.0, np.linalg.norm(u - s * v) / 2.0)))


# -- random data ------------------------------------------------------------------------------------
def random_rotation(rng) -> np.ndarray:
    q = rng.normal(size=4)
    return Rotation.from_quat(q / np.linalg.norm(q)).as_matrix()


def random_rigid(rng, scale: float = 0.5) -> np.ndarray:
    """Random rigid transform: uniform rotation, normal translation of the given scale."""
    return rigid(random_rotation(rng), rng.normal(scale=scale, size=3))


def random_spd(rng, n: int, cond: float = 10.0) -> np.ndarray:
    """Random symmetric positive definite (n, n) with eigenvalues in [1, cond]."""
    Q, _ = np.linalg.qr(rng.normal(size=(n, n)))
    ev = np.exp(rng.uniform(0.0, np.log(cond), n))
    M = (Q * ev) @ Q.T
    return 0.5 * (M + M.T)


def random_spring_stiffness(rng, k: float = 1.0, length: float = 1.0, cond: float = 10.0):
    """Random 6x6 SPD spring stiffness with translation/rotation coupling, in physical units:
    force/length ~ k, moment/rotation ~ k length^2."""
    d = np.array([1, 1, 1, length, length, length], dtype=float)
    return k * random_spd(rng, 6, cond) * np.outer(d, d)


ELEMENT_KINDS = ("fixed", "actuator", "passive", "spring", "spring1", "coupled")


def build_chain(kinds, rng, name: str = "c", *, base: bool = True, tool: bool = True,
                passive_axes=None) -> ChainBuilder:
    """A :class:`ChainBuilder` with the given element kinds, random data from ``rng``.

    passive entries get 1..3 random axes (a U or S joint when several), unless ``passive_axes``
    (a list of axes) is given; coupled entries are parallelogram-like (two rotations with
    coefficients +c, -c around a random fixed transform).
    """
    b = ChainBuilder(name, base=random_rigid(rng) if base else None)
    for kind in kinds:
        if kind == "fixed":
            b.fixed(random_rigid(rng))
        elif kind == "actuator":
            b.actuator(str(rng.choice(AXES)), stiffness=float(rng.uniform(1.0, 10.0)),
                       initial=float(rng.uniform(-1, 1)))
        elif kind == "passive":
            axes = passive_axes or [str(a) for a in rng.choice(AXES, size=int(rng.integers(1, 4)))]
            b.passive(axes, initial=rng.uniform(-1, 1, len(axes)))
        elif kind == "spring":
            b.spring(f"s{len(b._springs)}", random_spring_stiffness(rng))
        elif kind == "spring1":
            b.spring1(str(rng.choice(AXES)), stiffness=float(rng.uniform(1.0, 10.0)))
        elif kind == "coupled":
            ax = str(rng.choice(AXES[3:]))
            c = float(rng.uniform(0.5, 2.0))
            b.coupled([(ax, c), random_rigid(rng), (ax, -c)], initial=float(rng.uniform(-1, 1)))
        else:  # pragma: no cover - test bug
            raise ValueError(kind)
    if tool:
        b.fixed(random_rigid(rng))
    return b


def random_values(chain, rng, springs: bool = True) -> np.ndarray:
    """Random variable vector (n_vars,): angles/lengths in [-1, 1], springs too unless disabled."""
    x = rng.uniform(-1.0, 1.0, chain.n_vars)
    if not springs:
        x[chain.theta] = 0.0
    return x


@st.composite
def random_chains(draw, kinds=ELEMENT_KINDS, min_size=1, max_size=8):
    """Hypothesis strategy: (chain, x) for a random element sequence and random numeric data."""
    seq = draw(st.lists(st.sampled_from(kinds), min_size=min_size, max_size=max_size)
               .filter(lambda s: any(k != "fixed" for k in s)))
    seed = draw(st.integers(0, 2**32 - 1))
    rng = np.random.default_rng(seed)
    chain = build_chain(seq, rng).build()
    return chain, random_values(chain, rng)


@st.composite
def spanning_chains(draw, max_passive=5, max_extra=4):
    """Hypothesis strategy: (chain, x, n_passive) for a chain whose springs span all twists (one
    6-dof spring, so S = J_theta K_theta^-1 J_theta^T is invertible) with ``n_passive`` single-axis
    passive joints at generic places (a random fixed transform after every element) and some extra
    actuators / 1-dof springs; springs at zero."""
    n_passive = draw(st.integers(0, max_passive))
    extra = draw(st.lists(st.sampled_from(["actuator", "spring1"]), max_size=max_extra))
    order = draw(st.permutations(["spring"] + ["passive"] * n_passive + extra))
    rng = np.random.default_rng(draw(st.integers(0, 2**32 - 1)))
    b = ChainBuilder("c", base=random_rigid(rng))
    for k in order:
        if k == "passive":
            b.passive(str(rng.choice(AXES)), initial=float(rng.uniform(-1, 1)))
        elif k == "spring":
            b.spring("s", random_spring_stiffness(rng))
        elif k == "spring1":
            b.spring1(str(rng.choice(AXES)), stiffness=float(rng.uniform(1.0, 10.0)))
        else:
            b.actuator(str(rng.choice(AXES)), stiffness=float(rng.uniform(1.0, 10.0)))
        b.fixed(random_rigid(rng))
    chain = b.build()
    return chain, random_values(chain, rng, springs=False), n_passive


def compliance_of_springs(chain) -> np.ndarray:
    """K_theta^-1 (m, m) assembled from the chain's spring blocks (numpy inverse of each block)."""
    m = len(chain.theta)
    C = np.zeros((m, m))
    for block in chain.springs:
        idx = np.array(block.theta)
        C[np.ix_(idx, idx)] = np.linalg.inv(block.stiffness)
    return C


# -- robots ----------------------------------------------------------------------------------------
def with_frames(robot, base=None, tool=None, name=None) -> Robot:
    """The same robot with every chain's base pre-multiplied by ``base`` (a change of world frame)
    and/or its tool post-multiplied by ``tool`` (a new tool frame fixed to the platform)."""
    chains = []
    for c in robot.chains:
        C = np.array(c.constants)
        if base is not None:
            C[0] = np.asarray(base) @ C[0]
        if tool is not None:
            C[-1] = C[-1] @ np.asarray(tool)
        chains.append(replace(c, constants=C))
    return Robot(name=name or robot.name, chains=tuple(chains), units=dict(robot.units),
                 source=robot.source)


def ups_geometry(chain):
    """Base point b (3,) and platform point a (3,) (platform frame) of a U-P-S chain of the shipped
    6-UPS file: the U joint sits at the base transform's origin, the S joint at the origin of the
    frame that the last constant transform (S frame -> tool frame) starts from."""
    b = chain.constants[0][:3, 3].copy()
    F = chain.constants[-1]
    a = -F[:3, :3].T @ F[:3, 3]  # origin of the S frame seen from the tool (platform) frame
    return b, a


def gosselin_stiffness(b, a, k, position, rotation_matrix):
    """K = J^T diag(k) J of a 6-UPS (actuator springs only, Gosselin 1990).

    Rows J_i = (n_i, r_i x n_i): unit leg vector n_i from base point b_i to platform point
    A_i = p + R a_i, and r_i = A_i - p the platform point relative to the tool point.
    Returns K (6, 6), J (n_legs, 6) and the leg lengths (n_legs,).
    """
    r = (np.asarray(rotation_matrix) @ np.asarray(a).T).T
    A = np.asarray(position) + r
    legs = A - np.asarray(b)
    lengths = np.linalg.norm(legs, axis=1)
    n = legs / lengths[:, None]
    J = np.hstack([n, np.cross(r, n)])
    K = J.T @ np.diag(np.asarray(k, dtype=float)) @ J
    return K, J, lengths


def orthoglide_x_geometry(path) -> dict:
    """The x chain's geometry of an Orthoglide example file (3-PUU or 3-PRPaR), read with plain yaml
    (not the library's loader) and checked against the chain layout the closed forms assume:
    base Tz(b); actuator tx; fixed [Rz(180deg), Tx(foot)]; foot spring; fixed [Rz(180deg), Tz(-h)]
    with h = b; passive joint(s); the leg (fixed Tx(L) + spring, or a parallelogram of length L);
    passive joint(s); fixed Tx(platform). Returns foot, offset (h), base_tz (b), leg (L), platform,
    and the actuator's stiffness and initial value."""
    import yaml

    data = yaml.safe_load(Path(path).read_text())
    chain = data["chains"][0]
    el = chain["elements"]
    assert list(chain["base"]) == ["tz"], chain["base"]
    b = float(chain["base"]["tz"])
    assert el[0]["actuator"] == "tx"
    (r1, t1), (r2, t2) = el[1]["fixed"], el[3]["fixed"]
    assert r1 == r2 == {"rz": "180deg"} and list(t1) == ["tx"] and list(t2) == ["tz"]
    foot, h = float(t1["tx"]), -float(t2["tz"])
    assert el[2] == {"spring": "foot"}
    assert float(data["springs"]["foot"]["beam"]["length"]) == foot  # the foot beam is that arm
    if "parallelogram" in el[5]:
        leg = float(el[5]["parallelogram"]["length"])
        platform = el[7]["fixed"]
    else:
        assert list(el[5]["fixed"]) == ["tx"] and el[6] == {"spring": "leg"}
        leg = float(el[5]["fixed"]["tx"])
        platform = el[8]["fixed"]
    assert list(platform) == ["tx"]
    return {"foot": foot, "offset": h, "base_tz": b, "leg": leg, "platform": float(platform["tx"]),
            "stiffness": float(el[0]["stiffness"]), "initial": float(el[0]["initial"])}
