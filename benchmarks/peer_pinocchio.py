"""The peer loop: what a user would write for the 3-PUU Orthoglide without pkmstiff.

Per posture, in a Python loop:
  * closed-form inverse kinematics of each P-U-U leg (the platform only translates);
  * Pinocchio (``import pinocchio as pin``) for each leg's geometric Jacobian at the tool point
    (``pin.computeFrameJacobian``, LOCAL_WORLD_ALIGNED: translation and rotation, world axes);
  * numpy for the bordered system of the paper's eq. (9) per leg,
        [ S      J_q ] [ F  ]   [ dt ]
        [ J_q^T  0   ] [ dq ] = [ 0  ],      S = J_theta K_theta^-1 J_theta^T,
    whose upper-left 6x6 block of the inverse is the leg's stiffness (``np.linalg.solve`` with the
    right-hand side [I_6; 0]), rotations weighed by the robot length scale L as a careful user
    would (twists (v, L w): the system is then unit-free and O(1));
  * the sum over the legs and its inverse (the compliance).

The legs are built as Pinocchio models from pkmstiff's chain data (the robot file's elements): one
1-dof joint per elementary op (PX PY PZ RX RY RZ) placed by the chain's constant transforms, the
tool point an operational frame. The spring compliances K_theta^-1 are the chain's. pkmstiff is
used only to build the models (not timed) and, in ``check``, as the reference.

Run (one BLAS thread):
    OPENBLAS_NUM_THREADS=1 python benchmarks/peer_pinocchio.py [--postures 200] [--repeat 9]
It asserts that its stiffness equals pkmstiff's to round-off (relative 1e-9) and prints the median
time per posture. Needs Pinocchio: ``pip install 'pkmstiff[bench]'`` (``pin`` on PyPI).
"""

import argparse
import math
import time
from pathlib import Path

import numpy as np
import pinocchio as pin

import pkmstiff

ROOT = Path(__file__).resolve().parents[1]
ROBOT = ROOT / "examples" / "orthoglide_3puu.yaml"
JOINTS = (pin.JointModelPX, pin.JointModelPY, pin.JointModelPZ,
          pin.JointModelRX, pin.JointModelRY, pin.JointModelRZ)


def _se3(T):
    return pin.SE3(np.array(T[:3, :3]), np.array(T[:3, 3]))


class Leg:
    """One P-U-U leg: its Pinocchio model, its spring compliance and the closed-form IK data."""

    def __init__(self, chain, L):
        model = pin.Model()
        parent = 0
        for k, axis in enumerate(chain.op_axes):  # T = C_0 E_1 C_1 ... E_n C_n
            parent = model.addJoint(parent, JOINTS[int(axis)](), _se3(chain.constants[k]),
                                    f"op{k}")
        self.frame = model.addFrame(pin.Frame("tool", parent, _se3(chain.constants[-1]),
                                              pin.FrameType.OP_FRAME))
        self.model, self.data = model, model.createData()
        self.P = np.array(chain.incidence)                  # op values s = P x
        self.theta, self.passive = chain.theta, chain.passive
        self.n_vars = chain.n_vars
        self.C = np.array(chain.spring_compliance)           # K_theta^-1
        self.D = np.array([1, 1, 1, L, L, L], dtype=float)  # twist scale
        self.DD = np.outer(self.D, self.D)
        self.Pt, self.Pq = self.P[:, chain.theta], self.P[:, chain.passive]
        self.rhs = np.zeros((6 + len(chain.passive), 6))     # [I_6; 0]
        self.rhs[:6] = np.eye(6)
        # closed-form IK: the leg is  base C_0, carriage q along x, foot (C_1..C_7, springs at
        # zero) to the first U joint (ry q1, rz q2), leg l along x, second U joint (rz q3, ry q4),
        # tool offset d along x (C_17 with the platform's rotation). The platform translates, so
        # q3 = -q2, q4 = -q1.
        C = chain.constants
        self.RB, self.tB = C[0][:3, :3], C[0][:3, 3]
        foot = np.linalg.multi_dot(list(C[1:8]))
        assert np.allclose(foot[:3, :3], np.eye(3)) and list(chain.op_axes[7:9]) == [4, 5]
        self.tf = foot[:3, 3]
        self.l, self.d = C[9][0, 3], C[17][0, 3]
        a, (p1, p2, p3, p4) = chain.actuated[0], chain.passive
        self.ia, self.ip = a, (p1, p2, p3, p4)

    def ik(self, p):
        """Chain variables (n_vars,) for the tool point p (world), platform orientation fixed."""
        w = self.RB.T @ (p - self.tB) - self.tf
        q2 = math.asin(w[1] / self.l)
        q1 = math.asin(-w[2] / (self.l * math.cos(q2)))
        x = np.zeros(self.n_vars)
        x[self.ia] = w[0] - self.d - self.l * math.cos(q1) * math.cos(q2)
        x[list(self.ip)] = (q1, q2, -q2, -q1)
        return x

    def stiffness(self, x):
        """The leg's stiffness (6, 6) at variables x by the bordered system of eq. (9)."""
        J_ops = pin.computeFrameJacobian(self.model, self.data, self.P @ x, self.frame,
                                         pin.LOCAL_WORLD_ALIGNED)
        DJ = self.D[:, None] * J_ops                          # scaled twist rows
        Jt, Jq = DJ @ self.Pt, DJ @ self.Pq                   # springs' and passive joints' columns
        n = Jq.shape[1]
        A = np.zeros((6 + n, 6 + n))
        A[:6, :6] = Jt @ self.C @ Jt.T                        # S
        A[:6, 6:] = Jq
        A[6:, :6] = Jq.T
        Ks = np.linalg.solve(A, self.rhs)[:6]
        return Ks * self.DD                                   # back to (N/mm, N mm/rad)


class Peer:
    """The peer loop over the robot's legs."""

    def __init__(self, robot):
        self.legs = [Leg(c, robot.length_scale) for c in robot.chains]

    def evaluate(self, p):
        """(stiffness K (6, 6), compliance C (6, 6), chain variables) at the tool point p."""
        xs = [leg.ik(p) for leg in self.legs]
        K = sum(leg.stiffness(x) for leg, x in zip(self.legs, xs))
        return K, np.linalg.inv(K), xs

    def loop(self, points):
        return [self.evaluate(p) for p in points]


def points(n, seed=0):
    """n tool points in the Orthoglide's cube [-73.65, 126.35]^3 mm (its Cartesian workspace)."""
    return np.random.default_rng(seed).uniform(-73.65, 126.35, (n, 3))


def scaled_error(A, B, L):
    """max |A - B| over max |B|, both in unit-free coordinates (twist scale (1, 1, 1, L, L, L))."""
    D = np.array([1, 1, 1, L, L, L], dtype=float)
    S = np.outer(D, D)
    return float(np.abs((A - B) / S).max() / np.abs(B / S).max())


def check(robot, peer, pts, tol=1e-9):
    """Assert that the peer computes pkmstiff's stiffness and compliance, to round-off.

    Stiffness: the peer's eq. 9 at pkmstiff's posture variables against pkmstiff's K and C. Both
    compute them from the same Jacobians by different round-off paths (LU of the bordered system
    here, null-space elimination in pkmstiff), in unit-free coordinates where cond(K) <= 5e3 on
    this workspace: EPS cond ~ 1e-12, so 1e-9 relative leaves a margin of 1e3 (measured ~1e-12).
    IK: the closed form is exact, pkmstiff's Levenberg-Marquardt stops at a pose residual of
    1e-10 L; the variables agree within 1e-9 L (the residual amplified by cond(J) <~ 10). The
    end-to-end difference (returned, ~1e-9 for C) is that IK tolerance amplified, not round-off.
    Returns (round-off difference, end-to-end difference), relative in scaled coordinates."""
    posture = robot.posture(pts)
    res = robot.stiffness(posture)
    L = robot.length_scale
    same, end = 0.0, 0.0
    for i, p in enumerate(pts):
        xs_ref = [v[i] for v in posture.variables]
        K = sum(leg.stiffness(x) for leg, x in zip(peer.legs, xs_ref))
        same = max(same, scaled_error(K, res.stiffness[i], L),
                   scaled_error(np.linalg.inv(K), res.compliance[i], L))
        K, C, xs = peer.evaluate(p)
        end = max(end, scaled_error(K, res.stiffness[i], L), scaled_error(C, res.compliance[i], L))
        for x, ref in zip(xs, xs_ref):
            assert np.allclose(x, ref, rtol=0, atol=1e-9 * L), (x, ref)
    assert same <= tol, f"peer and pkmstiff differ by {same:.3g} (relative, scaled)"
    return same, end


def time_per_posture(peer, pts, repeat):
    """Median over ``repeat`` runs of the loop over pts, per posture (s)."""
    times = []
    for _ in range(repeat):
        t = time.perf_counter()
        peer.loop(pts)
        times.append(time.perf_counter() - t)
    return float(np.median(times)) / len(pts)


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--postures", type=int, default=200)
    ap.add_argument("--repeat", type=int, default=9)
    args = ap.parse_args()
    robot = pkmstiff.load(ROBOT)
    peer = Peer(robot)
    pts = points(args.postures)
    same, end = check(robot, peer, pts[:50])
    t = time_per_posture(peer, pts, args.repeat)
    print(f"peer loop (closed-form IK, Pinocchio {pin.__version__} Jacobians, numpy eq. 9), "
          f"{robot.name}: {t * 1e6:.1f} us/posture (median of {args.repeat} runs over "
          f"{len(pts)} postures); K and C equal pkmstiff's to {same:.2g} at the same variables, "
          f"{end:.2g} with its own IK (scaled, relative)")


if __name__ == "__main__":
    main()
