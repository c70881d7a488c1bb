"""The numerical constants and conventions that every algorithm and both compute backends share.

A leaf module (it imports numpy only): the tolerances of the rank, round-off and accuracy decisions,
the pivot limits of the fast paths and their hand-off to the robust ones, the Levenberg-Marquardt
schedule of the inverse kinematics, the scalings that make every decision unit-free, and the layout
of a chain's free variables. :mod:`pkmstiff._backends.numpy` and :mod:`pkmstiff._backends.numba`
(and the compiled kernels, which read the constants at compile time) take them from here, so that a
tolerance is changed in one place for both backends.

Scalings. Rotations are weighed against translations with the robot length scale L: a twist
(v, w) is scaled to (v, L w) and a wrench (f, m) to (f, m / L) by :func:`twist_scale`
(1, 1, 1, L, L, L); a chain variable is scaled by :func:`variable_scale` (1 for lengths, 1/L for
angles), so that scaled Jacobians J_s = D J col have O(1) entries and tolerances are in length and
force units.
"""

from __future__ import annotations

import numpy as np

__all__ = [
    "EPS", "RANK_TOL", "MOBILITY_TOL", "ROUNDOFF_TOL", "ACCURACY_TOL", "FAST_PIVOT_TOL",
    "BASIS_PIVOT_TOL", "PIVOT_TOL", "STALL_TOL", "SINGULAR_TOL", "LM_LAMBDA0", "LM_SHRINK",
    "LM_GROW", "LM_LAMBDA_MIN", "LM_LAMBDA_MAX", "LM_FLOOR", "LM_TINY", "ROTVEC_SMALL",
    "ROTVEC_NEAR_PI", "twist_scale", "variable_scale", "free_layout", "not_finite", "Scaled",
]

EPS = float(np.finfo(float).eps)

# -- rank and round-off decisions (unloaded stiffness, eq. 9) -------------------------------------
#: relative singular-value tolerance for the rank of scaled Jacobians
RANK_TOL = 1e-9
#: eigenvalue tolerance of the summed constraint projectors (manipulator rank)
MOBILITY_TOL = 1e-12
#: relative round-off of a computed 6x6 stiffness in scaled coordinates (twists (v, L w)): the
#: robust path's K has entry errors of a few EPS lambda_max per rounding stage (bordered LU solve,
#: its two substitutions, the product with the basis, the symmetrisation, the sum over chains:
#: c = 10 stages), and the 2-norm of an n x n error is at most n times its largest entry (n = 6);
#: eigvalsh, which checks it, adds about n EPS lambda_max of its own. So a computed eigenvalue
#: below -ROUNDOFF_TOL lambda_max cannot come from a positive semidefinite matrix plus round-off
#: (the result is garbage: NumericalError), and eigenvalues within ROUNDOFF_TOL lambda_max of zero
#: are zero to working accuracy (a singular stiffness). 1.3e-14; the shipped examples' chains,
#: which are exactly semidefinite, come out at -4.4e-16 lambda_max at worst (2 EPS).
ROUNDOFF_TOL = 10 * 6 * EPS
#: the largest estimated relative error (of a chain stiffness, relative to its largest entry in
#: scaled coordinates) with which the robust path returns a result, else NumericalError: three
#: significant digits by an a-priori bound (:func:`pkmstiff.stiffness.chain_stiffness`) that is
#: pessimistic where springs are far apart (it bounds the error of the stiff directions by the
#: conditioning, while the soft directions, which make the compliance, are usually accurate to
#: round-off: a 6-dof spring 1e9 times stiffer in five directions than in the sixth,
#: tests/test_loaded.py's bar, estimates 1.4e-5 and is right to 1e-9). The shipped examples
#: estimate at most 2.4e-11; the 3-PUU variants this refuses estimate 3e2 to 1e228 (a leg beam
#: 1e12 times longer, a platform offset 1e12 times longer, actuators 1e200 times softer, a foot
#: section area of 1e-308), where the computed stiffness was wrong in its leading digits (1e-3 off
#: for the leg) or indefinite.
ACCURACY_TOL = 1e-3

# -- the fast paths and their hand-off to the robust ones ----------------------------------------
#: Cholesky pivot ratio (smallest pivot^2 over the largest diagonal) below which the fast path of
#: the unloaded stiffness hands a posture to the robust (SVD) path
FAST_PIVOT_TOL = 1e-9
#: the constraint basis of the fast path (the complement of range J_q) is accepted where its
#: quality ratio is above this (Householder: |R_kk| over the column norm; pivoted elimination:
#: the smallest pivot over the largest entry), else the robust path takes the posture
BASIS_PIVOT_TOL = 1e-6
#: smallest pivot (relative) of the compiled kernels' pivoted elimination for the null-space forms
#: of the loaded mode (Newton step, internal stability); below it the full system is solved
PIVOT_TOL = 1e-10
#: the largest relative wrench error (of the load's size) with which the platform Newton accepts
#: an iterate once the pose can no longer be resolved (a very stiff structure under a small load):
#: six significant digits of the load. The default tolerance (1e-10) is met well before that on
#: ordinary structures; what stalls above it has no meaningful answer at this pose resolution.
STALL_TOL = 1e-6
#: smallest singular value over the largest below which a scaled loaded stiffness is singular
SINGULAR_TOL = 1e-15

# -- Levenberg-Marquardt schedule of the inverse kinematics (both backends) ----------------------
#: starting damping
LM_LAMBDA0 = 1e-3
#: an accepted step divides the damping by this (down to LM_LAMBDA_MIN) ...
LM_SHRINK = 3.0
LM_LAMBDA_MIN = 1e-9
#: ... a rejected one multiplies it by this; a posture stops once it reaches LM_LAMBDA_MAX
LM_GROW = 4.0
LM_LAMBDA_MAX = 1e12
#: damping of A + lam (diag A + floor), floor = LM_FLOOR max(diag A) + LM_TINY (no zero pivot)
LM_FLOOR = 1e-6
LM_TINY = 1e-300

# -- rotation vectors (pose errors) --------------------------------------------------------------
#: below this |skew part| the factor angle / sin(angle) is its series 1 + angle^2 / 6
ROTVEC_SMALL = 1e-8
#: (trace - 1) / 2 below -1 + this: the angle is within ~1e-3 of pi, the axis comes from the
#: symmetric part (quaternion route)
ROTVEC_NEAR_PI = 5e-7


def twist_scale(L) -> np.ndarray:
    """(1, 1, 1, L, L, L): the twist (v, w) -> (v, L w) and wrench (f, m) -> (f, m / L) scaling."""
    L = float(L)
    return np.array([1.0, 1.0, 1.0, L, L, L])


def variable_scale(chain, L) -> np.ndarray:
    """(n_vars,) the scale of each chain variable: 1 for lengths, 1/L for angles (J col is then
    the Jacobian per scaled variable)."""
    return np.where(chain.var_prismatic, 1.0, 1.0 / L)


def free_layout(chain):
    """The chain's free variables (passive and springs, sorted) (nf,), each variable's position
    among them (n_vars,) (-1 for actuated), and the positions of the springs (m,) and of the
    passive joints (n_passive,) among them; int64 arrays."""
    free = np.sort(np.concatenate([chain.passive, chain.theta])).astype(np.int64)
    fpos = np.full(chain.n_vars, -1, dtype=np.int64)
    fpos[free] = np.arange(len(free))
    return free, fpos, fpos[chain.theta], fpos[chain.passive]


def not_finite(a) -> np.ndarray:
    """(N,) True where a (N, ...) has a NaN or inf entry."""
    return ~np.isfinite(a.reshape(len(a), -1)).all(axis=1)


class Scaled:
    """Scalings of one chain for the loaded mode: twist rows D, variable columns col (1 for
    lengths, 1/L for angles), and the spring stiffness over the free variables (passive and
    theta), per posture.

    ``K_theta`` is (N, m, m) or (1, m, m) (broadcast over the batch); for a posture-dependent
    spring it is the value at the unloaded posture, held constant during the loaded solve."""

    def __init__(self, chain, L, K_theta=None):
        self.L = float(L)
        self.D = twist_scale(L)
        self.col = variable_scale(chain, L)
        self.free = free_layout(chain)[0]
        self.nf = nf = len(self.free)
        Kt = chain.spring_stiffness[None] if K_theta is None else np.asarray(K_theta)
        self.K_theta = Kt
        pos = np.searchsorted(self.free, chain.theta)
        K = np.zeros((len(Kt), nf, nf))
        K[:, pos[:, None], pos[None, :]] = Kt
        self.K_free = K
        cf = self.col[self.free]
        self.K_free_s = K * np.outer(cf, cf)
        diag = np.diagonal(self.K_free_s, axis1=1, axis2=2)
        # the force scale of the static tolerance: the stiffest spring (scaled), with no absolute
        # floor, so that scaling every spring by s scales the tolerance by s (a floor of 1 made
        # the statics of springs of 1e-30 "converge" at any wrench)
        k_ref = np.max(diag, axis=1, initial=0.0)
        self.k_ref = np.where(k_ref > 0, k_ref, 1.0)
        self._ct = self.col[chain.theta]

    @property
    def K_theta_s(self):
        return self.K_theta * np.outer(self._ct, self._ct)

    def subset(self, idx) -> "Scaled":
        """The scalings at the postures idx (itself where the springs are one for the batch)."""
        if len(self.K_free) == 1:
            return self
        out = object.__new__(Scaled)
        out.__dict__.update(self.__dict__)
        out.K_theta, out.K_free, out.K_free_s = self.K_theta[idx], self.K_free[idx], self.K_free_s[idx]
        out.k_ref = self.k_ref[idx]
        return out
