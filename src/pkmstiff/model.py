"""Immutable description of a manipulator for the virtual joint method (VJM).

A :class:`Chain` is the serial product of the paper's eq. (1), from the base to the common tool point::

    T = C_0 E_1(s_1) C_1 E_2(s_2) ... E_n(s_n) C_n

where the ``C_k`` are constant transforms and each ``E_k`` is an *elementary op*: a translation along or
a rotation about one local axis (tx ty tz rx ry rz). The op values are linear in the chain's scalar
*variables* x: ``s = P x`` with a constant incidence matrix ``P`` (n_ops, n_vars). Most ops own one
variable; an actuated joint's op carries two, the actuated coordinate and its virtual spring
(``V_a(q0 + theta0)``), and a parallelogram's two rotations carry one passive variable with
coefficients +1 and -1. Variables have one of three roles:

``actuated``  the actuated coordinate q_a, locked in stiffness analysis (found by inverse kinematics);
``passive``   a passive joint coordinate q (found by IK, free in stiffness analysis);
``spring``    a virtual spring coordinate theta (zero in the rigid model), with stiffness K_theta.

The per-posture state (variable values) lives in :class:`pkmstiff.posture.Posture`, never here.
"""

from __future__ import annotations

import functools

from dataclasses import dataclass, field

import numpy as np

from ._util.checks import finite_float, positive_float, short_repr
from .errors import InputError, ModelError
from .robotpack import RobotPack
from .transforms import AXES, elementary, is_prismatic, segment_spring

__all__ = ["Variable", "SpringBlock", "ElementInfo", "PointMass", "Chain", "ChainBuilder",
           "RobotModel", "RobotPack", "is_spd_scaled", "with_link_segments", "MAX_LINK_SEGMENTS"]

#: the most segments of one ``link`` element (each adds a 6-dof spring, 6 chain variables)
MAX_LINK_SEGMENTS = 64

ROLES = ("actuated", "passive", "spring")


@dataclass(frozen=True)
class Variable:
    """One scalar variable of a chain.

    role : ``"actuated"``, ``"passive"`` or ``"spring"``.
    label : human-readable name, e.g. ``"actuator tx"``, ``"passive rz"``, ``"foot.ry"``.
    element : index of the element (in the chain's ``elements`` list) that defines it.
    prismatic : True if it moves along an axis (length unit), False for a rotation (rad).
    """

    role: str
    label: str
    element: int
    prismatic: bool


@dataclass(frozen=True, eq=False)
class SpringBlock:
    """A virtual spring: its variables (indices into the chain's theta vector) and stiffness matrix.

    stiffness : (k, k) symmetric positive definite, k = 1 (actuator or 1-dof spring) or 6
        (6-dof spring, order Tx Ty Tz Rx Ry Rz in the spring's local frame).
    """

    name: str
    kind: str  # "actuator", "spring1", "spring" or "parallelogram"
    theta: tuple
    stiffness: np.ndarray
    element: int
    #: for a posture-dependent spring: the variable it depends on and a function
    #: values (N,) -> stiffness (N, k, k); ``stiffness`` then holds its value at the initial value.
    depends_on: int | None = None
    stiffness_fn: object = None
    #: the generalized force (k,) the spring carries at assembly, K theta_0 (the force along or
    #: moment about an actuator's or 1-dof spring's axis; the wrench Fx Fy Fz Mx My Mz of a 6-dof
    #: spring in its local frame): positive theta_0 is a deflection of the distal side along the
    #: spring's + axes, so a positive force is tension, pulling the distal side back toward the
    #: base (:mod:`pkmstiff.preload`); None for none
    preload: np.ndarray | None = None


@dataclass(frozen=True)
class ElementInfo:
    """What an element of the description was, for reports: its kind, a label and its variables.

    For a ``link`` element, ``segments`` is the number of segments it was built with and ``auto``
    whether the user asked for ``segments="auto"`` (the loaded mode then chooses the number).
    For ``actuator`` and ``passive`` elements, ``limits`` is one ``(lower, upper)`` pair per joint
    coordinate of the element (the actuated one; each passive axis in order), in the length unit
    or rad; ``(-inf, inf)`` where none was given; empty for other elements."""

    kind: str
    label: str
    variables: tuple
    segments: int = 1
    auto: bool = False
    limits: tuple = ()


@dataclass(frozen=True)
class PointMass:
    """A mass a chain carries (a dead load under gravity), lumped at its centre of mass.

    label : str; mass : float (the robot's mass unit, > 0); element : index of the element that
    defines it. ``after_op`` : the op whose frame A_k (:func:`pkmstiff.kinematics.op_frames`) the
    mass moves with, -1 for the chain's base (a mass there loads no joint); ``point`` : (3,) its
    centre of mass in that frame (length unit)."""

    label: str
    mass: float
    after_op: int
    point: tuple
    element: int


@dataclass(frozen=True, eq=False)
class Chain:
    """A serial kinematic chain with virtual springs, from the base to the tool point.

    Attributes
    ----------
    name : str
    constants : ndarray (n_ops + 1, 4, 4)
        The constant transforms C_0 .. C_n (base transform folded into C_0, tool into C_n).
    op_axes : ndarray of int (n_ops,)
        Axis 0..5 (tx..rz) of each elementary op.
    incidence : ndarray (n_ops, n_vars)
        P with op values ``s = P x``.
    variables : tuple of Variable (n_vars)
    initial : ndarray (n_vars,)
        IK starting values (0 for springs).
    springs : tuple of SpringBlock
    elements : tuple of ElementInfo
    recipe : how the chain was built (for :func:`with_link_segments`)
    masses : tuple of PointMass (the loads of gravity, :mod:`pkmstiff.gravity`)
    """

    name: str
    constants: np.ndarray
    op_axes: np.ndarray
    incidence: np.ndarray
    variables: tuple
    initial: np.ndarray
    springs: tuple
    elements: tuple = ()
    #: the builder calls that made the chain, ``(base, ((method, args, kwargs), ...), tool)``, so
    #: that :func:`with_link_segments` can build it again with other numbers of link segments
    recipe: tuple = field(default=(), repr=False)
    masses: tuple = ()
    actuated: np.ndarray = field(init=False, repr=False)
    passive: np.ndarray = field(init=False, repr=False)
    theta: np.ndarray = field(init=False, repr=False)
    spring_stiffness: np.ndarray = field(init=False, repr=False)
    spring_compliance: np.ndarray = field(init=False, repr=False)
    #: the chain's description as the compiled kernels' arguments, built here once:
    #: (axes (n_ops,), consts (n_ops + 1, 4, 4), moves (n_ops + 1,) whether C_k is not the
    #: identity, and the incidence matrix as triplets top, tvar, tcoef (op, variable, coefficient))
    kernel_pack: tuple = field(init=False, repr=False)
    #: [(op, [(variable, coefficient), ...])] for the rotation ops driven by some variable
    trig_terms: tuple = field(init=False, repr=False)
    #: per-length-scale values the backends derive from the constant springs (their Cholesky
    #: factors), filled on first use; the chain itself never changes
    kernel_cache: dict = field(init=False, repr=False)

    def __post_init__(self):
        roles = [v.role for v in self.variables]
        set_ = object.__setattr__
        set_(self, "actuated", np.array([i for i, r in enumerate(roles) if r == "actuated"], dtype=int))
        set_(self, "passive", np.array([i for i, r in enumerate(roles) if r == "passive"], dtype=int))
        set_(self, "theta", np.array([i for i, r in enumerate(roles) if r == "spring"], dtype=int))
        m = len(self.theta)
        K = np.zeros((m, m))
        C = np.zeros((m, m))
        for block in self.springs:
            idx = np.array(block.theta)
            K[np.ix_(idx, idx)] = block.stiffness
            C[np.ix_(idx, idx)] = _spd_inverse(block.stiffness)
        set_(self, "spring_stiffness", K)
        set_(self, "spring_compliance", C)
        for arr in (self.constants, self.op_axes, self.incidence, self.initial, K, C):
            arr.setflags(write=False)
        self._build_kernel_pack()

    def _build_kernel_pack(self):
        """Set :attr:`kernel_pack`, :attr:`trig_terms` and an empty :attr:`kernel_cache`."""
        consts = np.ascontiguousarray(self.constants, dtype=float)
        eye = np.eye(4)
        moves = np.array([not np.array_equal(C, eye) for C in consts])
        top, tvar = np.nonzero(self.incidence)
        tcoef = np.ascontiguousarray(self.incidence[top, tvar], dtype=float)
        axes = np.ascontiguousarray(self.op_axes, dtype=np.int64)
        packed = (axes, consts, moves, top.astype(np.int64), tvar.astype(np.int64), tcoef)
        terms = tuple((k, [(int(tvar[t]), float(tcoef[t])) for t in np.nonzero(top == k)[0]])
                      for k in range(len(axes)) if axes[k] >= 3 and np.any(top == k))
        set_ = object.__setattr__
        set_(self, "kernel_pack", packed)
        set_(self, "trig_terms", terms)
        set_(self, "kernel_cache", {})

    @property
    def posture_dependent(self) -> bool:
        """True if some spring stiffness depends on the posture (e.g. a parallelogram)."""
        return any(b.depends_on is not None for b in self.springs)

    def spring_matrices(self, x) -> tuple:
        """K_theta and its inverse at postures x (N, n_vars): two arrays (N, m, m).

        Constant springs are broadcast (no copy); a posture-dependent spring is evaluated at its
        variable's value in x (for the loaded mode: the unloaded posture, held constant)."""
        x = np.atleast_2d(x)
        N, m = len(x), len(self.theta)
        if not self.posture_dependent:
            return (np.broadcast_to(self.spring_stiffness, (N, m, m)),
                    np.broadcast_to(self.spring_compliance, (N, m, m)))
        K = np.array(np.broadcast_to(self.spring_stiffness, (N, m, m)))
        C = np.array(np.broadcast_to(self.spring_compliance, (N, m, m)))
        for block in self.springs:
            if block.depends_on is None:
                continue
            idx = np.array(block.theta)
            Kb = block.stiffness_fn(x[:, block.depends_on])
            K[:, idx[:, None], idx[None, :]] = Kb
            C[:, idx[:, None], idx[None, :]] = np.linalg.inv(Kb)
        return K, C

    @property
    def n_vars(self) -> int:
        return len(self.variables)

    @property
    def n_ops(self) -> int:
        return len(self.op_axes)

    @property
    def op_prismatic(self) -> np.ndarray:
        """(n_ops,) bool: True for translation ops."""
        return self.op_axes < 3

    @property
    def var_prismatic(self) -> np.ndarray:
        """(n_vars,) bool: True for variables measured in length units."""
        return np.array([v.prismatic for v in self.variables], dtype=bool)

    @property
    def ik_unknowns(self) -> np.ndarray:
        """Indices of the variables found by inverse kinematics: actuated then passive, in chain order."""
        return np.sort(np.concatenate([self.actuated, self.passive]))

    @functools.cached_property
    def preload_deflection(self) -> np.ndarray:
        """theta_0 (m,) over :attr:`theta`: K_b^-1 p_b of each preloaded spring block, zero
        elsewhere; where the inverse and direct kinematics start the springs (read-only)."""
        out = np.zeros(len(self.theta))
        for b in (b for b in self.springs if b.preload is not None):
            out[np.array(b.theta)] = _spd_inverse(b.stiffness) @ np.asarray(b.preload, float)
        out.setflags(write=False)
        return out

    @functools.cached_property
    def joint_limits(self) -> tuple:
        """The joint ranges over the chain variables: ``(lower, upper)``, two read-only arrays
        (n_vars,) in the length unit or rad, from the elements' ``limits``
        (:attr:`ElementInfo.limits`); ``-inf`` / ``inf`` for springs, parallelograms and joints
        without limits. Built once, on first use (the chain never changes)."""
        lower, upper = np.full(self.n_vars, -np.inf), np.full(self.n_vars, np.inf)
        for element in self.elements:
            for v, (lo, hi) in zip(element.variables, element.limits):
                lower[v], upper[v] = lo, hi
        lower.setflags(write=False)
        upper.setflags(write=False)
        return lower, upper

    @functools.cached_property
    def limited(self) -> np.ndarray:
        """Indices (k,) of the variables with a finite lower or upper limit (empty for a chain
        without limits: the posture's limits check is then skipped)."""
        lower, upper = self.joint_limits
        out = np.flatnonzero(np.isfinite(lower) | np.isfinite(upper))
        out.setflags(write=False)
        return out

    def length_scale(self) -> float:
        """Sum of the constant translations' lengths: a size of the chain, for scaling (length unit)."""
        return float(np.linalg.norm(self.constants[:, :3, 3], axis=1).sum())


def frozen_record(cls, **fields):
    """``cls(**fields)`` of a frozen dataclass without its ``__init__`` (which sets each field by
    ``object.__setattr__``: ~0.4 us for a few fields, a sizeable part of the single-posture
    paths' results); ``fields`` must name every field (the callers build their results' exact
    field sets; tests compare them with the dataclass's)."""
    out = object.__new__(cls)
    out.__dict__.update(fields)
    return out


def is_spd_scaled(M: np.ndarray) -> bool:
    """Whether M is symmetric positive definite, judged on D^-1/2 M D^-1/2 (D its diagonal), so
    that graded matrices (N/mm beside N mm/rad entries, 1e8 apart) are judged by their
    correlations, not by their units. Symmetry to 1e-9 of the diagonal scale (what a hand-typed or
    FEA-exported matrix carries); definiteness by a Cholesky factorisation of the scaled matrix,
    which succeeds for every numerically positive definite matrix."""
    d = np.diag(M)
    if not (np.isfinite(M).all() and np.all(d > 0)):
        return False
    s = 1.0 / np.sqrt(d)
    Ms = M * s[:, None] * s[None, :]
    if np.abs(Ms - Ms.T).max() > 1e-9:
        return False
    try:
        np.linalg.cholesky(0.5 * (Ms + Ms.T))
    except np.linalg.LinAlgError:
        return False
    return True


def _spd_inverse(K: np.ndarray) -> np.ndarray:
    """Inverse of a symmetric positive definite matrix via Cholesky, symmetrized."""
    L = np.linalg.cholesky(K)
    Linv = np.linalg.solve(L, np.eye(len(K)))
    C = Linv.T @ Linv
    return 0.5 * (C + C.T)


def _recorded(method):
    """Record a builder call in the chain's recipe (outermost calls only)."""
    @functools.wraps(method)
    def call(self, *args, **kwargs):
        outer = not self._building
        if outer:
            self._recipe.append((method.__name__, args, kwargs))
        self._building = True
        try:
            return method(self, *args, **kwargs)
        except BaseException:
            if outer:
                self._recipe.pop()
            raise
        finally:
            if outer:
                self._building = False
    return call


class ChainBuilder:
    """Build a :class:`Chain` element by element, in the order from the base to the tool point.

    Every method returns the builder, so a chain reads like the paper's eq. (1)::

        chain = (ChainBuilder("x").actuator("tx", stiffness=4000.0)
                 .fixed(T_foot).spring("foot", K_foot).passive(["rz", "ry"])
                 .fixed(T_leg).spring("leg", K_leg).passive(["ry", "rz"]).build())
    """

    def __init__(self, name: str, base=None):
        if not isinstance(name, str) or not name:
            raise InputError(f"a chain name must be a non-empty string, got {short_repr(name)}",
                             argument="name")
        self.name = name
        self._elements = []
        self._base = base
        self._recipe = []
        self._building = False
        self._constants = [np.eye(4) if base is None else self._transform(base, "base")]
        self._axes = []
        self._columns = []  # per op: {var: coefficient}
        self._variables = []
        self._initial = []
        self._springs = []
        self._elements = []
        self._masses = []

    # -- argument checks (InputError naming the chain, the element and the argument) -------------
    @property
    def elements(self) -> tuple:
        """The elements added so far (ElementInfo), in order."""
        return tuple(self._elements)

    @property
    def pending_transform(self) -> np.ndarray:
        """The constant transform (4x4, a copy) accumulated since the last joint or spring: where
        the next element will be placed relative to the frame that the last one left."""
        return self._constants[-1].copy()

    def _where(self) -> str:
        return f"chain {self.name!r}, element {len(self._elements)}"

    def _error(self, message, argument):
        return InputError(f"{self._where()}: {message}", argument=argument)

    def _axis(self, axis, argument="axis") -> int:
        if not isinstance(axis, str) or axis not in AXES:
            raise self._error(f"{argument} must be one of {', '.join(AXES)}, got "
                              f"{short_repr(axis)}", argument)
        return AXES.index(axis)

    def _number(self, value, argument, positive=False) -> float:
        try:
            return positive_float(value, argument) if positive else finite_float(value, argument)
        except InputError as exc:
            raise self._error(str(exc), argument) from None

    def _limits(self, limits, n) -> tuple:
        """``limits`` of a joint element with ``n`` coordinates as n (lower, upper) float pairs:
        None for none ((-inf, inf) each); one pair, or (n = 1 or not) a list of n pairs; each
        pair lower <= upper, not NaN (an infinite bound is no bound on that side)."""
        if limits is None:
            return ((-np.inf, np.inf),) * n
        try:
            a = np.array(limits, dtype=float)
        except (TypeError, ValueError, OverflowError):
            raise self._error(f"limits must be [lower, upper] or a list of one such pair per "
                              f"axis, got {short_repr(limits)}", "limits") from None
        if a.shape == (2,) and n == 1:
            a = a[None]
        if a.shape != (n, 2):
            raise self._error(f"limits need one [lower, upper] pair per joint axis ({n}), got "
                              f"{short_repr(limits)}", "limits")
        if np.isnan(a).any():
            raise self._error(f"limits must be numbers, got {short_repr(limits)}", "limits")
        for i, (lo, hi) in enumerate(a):
            if not lo <= hi:
                raise self._error(f"limits of axis {i + 1}: the lower bound {lo:g} is above the "
                                  f"upper bound {hi:g}", "limits")
        return tuple((float(lo), float(hi)) for lo, hi in a)

    def _preload(self, preload, k):
        """``preload`` as k finite floats (a number for k = 1), or None: none (or all zero)."""
        if preload is None:
            return None
        try:
            a = np.array(preload, dtype=float).reshape(-1)
        except (TypeError, ValueError, OverflowError):
            a = None
        if a is None or a.shape != (k,) or not np.isfinite(a).all():
            want = "a finite number" if k == 1 else "six finite numbers [Fx, Fy, Fz, Mx, My, Mz]"
            raise self._error(f"preload must be {want}, got {short_repr(preload)}", "preload")
        return a if a.any() else None

    def _label(self, name, argument="name"):
        if name is not None and not isinstance(name, str):
            raise self._error(f"{argument} must be a string or None, got {short_repr(name)}",
                              argument)
        return name

    def _transform(self, T, argument="T") -> np.ndarray:
        try:
            a = np.array(T, dtype=float)
        except (TypeError, ValueError, OverflowError):
            raise self._error(f"{argument} must be a 4x4 array of numbers, got {short_repr(T)}",
                              argument) from None
        if a.shape != (4, 4):
            raise self._error(f"{argument} must be a 4x4 homogeneous transform, got shape "
                              f"{a.shape}", argument)
        if not np.isfinite(a).all():
            raise self._error(f"{argument} must be finite numbers; NaN or inf found", argument)
        return a

    # -- low level --------------------------------------------------------------------------------
    def _new_var(self, role, label, prismatic, initial=0.0):
        initial = self._number(initial, "initial")
        self._variables.append(Variable(role, label, len(self._elements), bool(prismatic)))
        self._initial.append(initial)
        return len(self._variables) - 1

    def _op(self, axis: int, coefficients: dict):
        self._axes.append(int(axis))
        self._columns.append(dict(coefficients))
        self._constants.append(np.eye(4))

    def _theta_of(self, var):
        return sum(1 for v in self._variables[:var] if v.role == "spring")

    def _element(self, kind, label, variables, **info):
        self._elements.append(ElementInfo(kind, label, tuple(variables), **info))
        return self

    # -- elements ---------------------------------------------------------------------------------
    @_recorded
    def fixed(self, T) -> "ChainBuilder":
        """Append a constant transform (4x4)."""
        self._constants[-1] = self._constants[-1] @ self._transform(T, "T")
        return self._element("fixed", "fixed", ())

    @_recorded
    def actuator(self, axis: str, stiffness: float, initial: float = 0.0, name: str | None = None,
                 limits=None, preload=None):
        """Actuated joint along/about ``axis`` with its 1-dof virtual spring (N/length or N length/rad);
        ``limits`` its joint range ``(lower, upper)`` (length unit or rad), None for none;
        ``preload`` the force (moment) it carries at assembly, positive in tension (pulling the
        distal side toward the base), None for none (:mod:`pkmstiff.preload`)."""
        a = self._axis(axis)
        limits = self._limits(limits, 1)
        stiffness = self._number(stiffness, "stiffness", positive=True)
        initial = self._number(initial, "initial")
        label = self._label(name) or f"actuator {axis}"
        q = self._new_var("actuated", label, is_prismatic(a), initial)
        th = self._new_var("spring", f"{label} spring", is_prismatic(a))
        self._op(a, {q: 1.0, th: 1.0})
        self._springs.append(SpringBlock(label, "actuator", (self._theta_of(th),),
                                         np.array([[stiffness]]), len(self._elements),
                                         preload=self._preload(preload, 1)))
        return self._element("actuator", label, (q, th), limits=limits)

    @_recorded
    def passive(self, axes, initial=None, name: str | None = None, limits=None):
        """Passive joint(s): one elementary axis or a list (U = two rotations, S = three);
        ``limits`` the joint range: one ``(lower, upper)`` pair per axis (a single pair for a
        single axis), None for none."""
        axes = [axes] if isinstance(axes, str) else list(axes) if isinstance(axes, (list, tuple)) \
            else [axes]
        for ax in axes:
            self._axis(ax, "axes")
        self._label(name)
        limits = self._limits(limits, len(axes))
        initial = [0.0] * len(axes) if initial is None else list(np.atleast_1d(initial))
        if len(initial) != len(axes):
            raise self._error(f"initial needs one value per passive axis ({len(axes)}), got "
                              f"{len(initial)}", "initial")
        made = []
        for ax, q0 in zip(axes, initial):
            a = AXES.index(ax)
            v = self._new_var("passive", f"{name or 'passive'} {ax}", is_prismatic(a), q0)
            self._op(a, {v: 1.0})
            made.append(v)
        return self._element("passive", name or "passive " + "".join(axes), made, limits=limits)

    @_recorded
    def spring(self, name: str, stiffness, preload=None) -> "ChainBuilder":
        """6-dof virtual spring V_s = Tx Ty Tz Rx Ry Rz with a 6x6 SPD stiffness in its local frame;
        ``preload`` the wrench (Fx Fy Fz Mx My Mz, local frame) it carries at assembly, with the
        sign of :meth:`actuator`'s (``K theta_0``), None for none."""
        if not isinstance(name, str) or not name:
            raise self._error(f"a spring name must be a non-empty string, got {short_repr(name)}",
                              "name")
        try:
            K = np.array(stiffness, dtype=float)
        except (TypeError, ValueError, OverflowError):
            raise self._error(f"spring {name!r}: stiffness must be a 6x6 array of numbers, got "
                              f"{short_repr(stiffness)}", "stiffness") from None
        if K.shape != (6, 6) or not np.isfinite(K).all():
            raise self._error(f"spring {name!r}: stiffness must be a 6x6 matrix of finite numbers, "
                              f"got {'shape ' + str(K.shape) if K.shape != (6, 6) else 'NaN/inf'}",
                              "stiffness")
        made = self._spring6(name, "spring", K, preload=self._preload(preload, 6))
        return self._element("spring", name, made)

    def _spring6(self, name, kind, K, order=(0, 1, 2, 3, 4, 5), preload=None) -> list:
        """The six ops and variables of a 6-dof spring ``name`` with stiffness ``K`` (6, 6),
        ``Tx Ty Tz Rx Ry Rz``; ``order`` the axes of its ops and variables in the chain (a
        permutation of 0..5; the spring's theta and ``K`` keep the ``Tx .. Rz`` order)."""
        made = {}
        for a in order:
            v = self._new_var("spring", f"{name}.{AXES[a]}", is_prismatic(a))
            self._op(a, {v: 1.0})
            made[a] = v
        made = [made[a] for a in range(6)]
        theta = tuple(self._theta_of(v) for v in made)
        self._springs.append(SpringBlock(name, kind, theta, np.array(K, dtype=float),
                                         len(self._elements), preload=preload))
        return made

    @_recorded
    def link(self, name: str, link, segments=1) -> "ChainBuilder":
        """A straight link along local x: the translation by its length followed by its tip
        spring (the pair ``fixed(Tx(L))`` + ``spring(name, K)``), or ``segments`` equal segments,
        each half its length, its spring at its middle, the other half
        (:func:`pkmstiff.transforms.segment_spring`).

        ``link`` is a :class:`pkmstiff.links.straight.StraightLink` (or any object with a
        ``length`` and a ``stiffness(start, end)`` of its parts: the part from ``start`` to
        ``end`` along x, clamped at ``start``, 6x6 in the link's axes at the part's tip). The
        unloaded stiffness does not depend on ``segments`` (the parts compose exactly); the
        loaded mode converges with it to a continuous beam (as 1/n^2). ``segments="auto"``
        builds one segment and lets :func:`pkmstiff.loaded.solve_loaded` choose the number.
        With one segment the springs are named ``name``, else ``name[1]`` .. ``name[n]``.
        """
        if not isinstance(name, str) or not name:
            raise self._error(f"a link name must be a non-empty string, got {short_repr(name)}",
                              "name")
        auto = isinstance(segments, str) and segments == "auto"
        n = 1 if auto else segments
        if isinstance(n, bool) or not isinstance(n, (int, np.integer)) or not 1 <= n <= MAX_LINK_SEGMENTS:
            raise self._error(f"segments must be an integer from 1 to {MAX_LINK_SEGMENTS} or "
                              f"'auto', got {short_repr(segments)}", "segments")
        length = getattr(link, "length", None)
        if not callable(getattr(link, "stiffness", None)) or length is None:
            raise self._error(f"link {name!r}: expected a straight link (pkmstiff.links.straight."
                              f"StraightLink: a length and the compliance of its parts), got "
                              f"{short_repr(link)}", "link")
        length = self._number(length, "link.length", positive=True)
        made, n = [], int(n)
        cuts = [length * i / n for i in range(n)] + [length]
        for i, (a, b) in enumerate(zip(cuts[:-1], cuts[1:])):
            K = np.asarray(link.stiffness(a, b), dtype=float)
            if K.shape != (6, 6) or not np.isfinite(K).all():
                raise self._error(f"link {name!r}: the stiffness of segment {i + 1} is not a "
                                  "finite 6x6 matrix", "link")
            if n == 1:  # the pair fixed(Tx(L)) + spring(name, K), bit for bit
                self._constants[-1] = self._constants[-1] @ elementary(0, b - a)
                made += self._spring6(name, "link", K)
                continue
            K, order = segment_spring(K, b - a, i)
            self._constants[-1] = self._constants[-1] @ elementary(0, 0.5 * (b - a))
            made += self._spring6(f"{name}[{i + 1}]", "link", K, order)
            self._constants[-1] = self._constants[-1] @ elementary(0, 0.5 * (b - a))
        return self._element("link", name, made, segments=n, auto=auto)

    @_recorded
    def spring1(self, axis: str, stiffness: float, name: str | None = None,
                preload=None) -> "ChainBuilder":
        """1-dof virtual spring along/about one local axis; ``preload`` as :meth:`actuator`'s."""
        a = self._axis(axis)
        stiffness = self._number(stiffness, "stiffness", positive=True)
        label = self._label(name) or f"spring1 {axis}"
        v = self._new_var("spring", label, is_prismatic(a))
        self._op(a, {v: 1.0})
        self._springs.append(SpringBlock(label, "spring1", (self._theta_of(v),),
                                         np.array([[stiffness]]), len(self._elements),
                                         preload=self._preload(preload, 1)))
        return self._element("spring1", label, (v,))

    @_recorded
    def mass(self, m: float, com=(0.0, 0.0, 0.0), name: str | None = None) -> "ChainBuilder":
        """A mass ``m`` (the robot's mass unit, > 0) carried by the body the chain has reached,
        its centre of mass ``com`` (3,) in the current frame (length unit): a dead load under
        gravity (:func:`pkmstiff.loaded.solve_loaded`'s ``gravity``); no op, no variable."""
        m = self._number(m, "m", positive=True)
        try:
            c = np.array(com, dtype=float)
        except (TypeError, ValueError, OverflowError):
            c = None
        if c is None or c.shape != (3,) or not np.isfinite(c).all():
            raise self._error(f"com must be three finite numbers [x, y, z], got "
                              f"{short_repr(com)}", "com")
        label = self._label(name) or f"mass {len(self._masses) + 1}"
        with np.errstate(all="ignore"):
            point = self._constants[-1][:3, :3] @ c + self._constants[-1][:3, 3]
        if not np.isfinite(point).all():
            raise self._error(f"com {short_repr(com)} overflows the float range once carried "
                              "into the chain's frame", "com")
        self._masses.append(PointMass(label, m, len(self._axes) - 1, tuple(point.tolist()),
                                      len(self._elements)))
        return self._element("mass", label, ())

    @_recorded
    def coupled(self, ops, initial: float = 0.0, name: str = "passive", role: str = "passive"):
        """One passive variable driving several ops: ``ops`` is a list of (axis, coefficient) or
        constant 4x4 transforms, in order (used by the parallelogram, q3 = -q1)."""
        if role not in ("passive", "actuated"):
            raise self._error(f"role must be 'passive' or 'actuated', got {short_repr(role)}",
                              "role")
        checked = []
        for o in ops if isinstance(ops, (list, tuple)) else [None]:
            if isinstance(o, np.ndarray):
                checked.append(self._transform(o, "ops"))
            elif isinstance(o, (list, tuple)) and len(o) == 2:
                checked.append((AXES[self._axis(o[0], "ops axis")],
                                self._number(o[1], "ops coefficient")))
            else:
                raise self._error("ops must be a list of (axis, coefficient) pairs and 4x4 "
                                  f"transforms, got {short_repr(ops)}", "ops")
        ops = checked
        v = self._new_var(role, self._label(name) or "passive",
                          all(is_prismatic(AXES.index(o[0])) for o in ops
                              if not isinstance(o, np.ndarray)), initial)
        for o in ops:
            if isinstance(o, np.ndarray):
                self._constants[-1] = self._constants[-1] @ o
            else:
                self._op(AXES.index(o[0]), {v: float(o[1])})
        return self._element("coupled", name, (v,))

    @_recorded
    def parallelogram_joint(self, axis: str, length: float, stiffness, *, initial: float = 0.0,
                            name: str = "parallelogram") -> "ChainBuilder":
        """A parallelogram element (paper eq. 22): passive q with R_axis(q) Tx(length) R_axis(-q),
        then a 6-dof spring whose stiffness ``stiffness(q)`` (q (N,) -> (N, 6, 6), local frame)
        depends on the posture's q. :func:`pkmstiff.links.parallelogram.parallelogram` adds one
        with the stiffness of its two bars; this is the builder's primitive."""
        if not callable(stiffness):
            raise ModelError("a parallelogram's stiffness is a function of its angle q, got "
                             f"{short_repr(stiffness)}", chain=self.name, element=len(self._elements))
        element = len(self._elements)
        q = self._new_var("passive", f"{name} {axis}", False, initial)
        self._op(AXES.index(axis), {q: 1.0})
        self._constants[-1] = self._constants[-1] @ elementary(0, float(length))
        self._op(AXES.index(axis), {q: -1.0})
        made = [q]
        for a, ax in enumerate(AXES):
            v = self._new_var("spring", f"{name}.{ax}", is_prismatic(a))
            self._op(a, {v: 1.0})
            made.append(v)
        theta = tuple(self._theta_of(v) for v in made[1:])
        self._springs.append(SpringBlock(name, "parallelogram", theta, stiffness(initial)[0],
                                         element, depends_on=q, stiffness_fn=stiffness))
        return self._element("parallelogram", name, made)

    def build(self, tool=None) -> Chain:
        """Finish the chain; ``tool`` is an optional constant transform after the last element."""
        constants = [c.copy() for c in self._constants]
        if tool is not None:
            constants[-1] = constants[-1] @ self._transform(tool, "tool")
        n_ops, n_vars = len(self._axes), len(self._variables)
        P = np.zeros((n_ops, n_vars))
        for k, col in enumerate(self._columns):
            for v, c in col.items():
                P[k, v] = c
        return Chain(
            name=self.name,
            constants=np.array(constants).reshape(n_ops + 1, 4, 4),
            op_axes=np.array(self._axes, dtype=int),
            incidence=P,
            variables=tuple(self._variables),
            initial=np.array(self._initial, dtype=float),
            springs=tuple(self._springs),
            elements=tuple(self._elements),
            recipe=(self._base, tuple(self._recipe), tool),
            masses=tuple(self._masses),
        )


def with_link_segments(chain: Chain, segments) -> Chain:
    """``chain`` built again with its ``segments="auto"`` links in ``segments`` segments (an int
    for all of them, or a dict {element index: n}); the chain itself if it has none. Built once
    per choice and kept in the chain's cache. The actuated and passive variables keep their order
    and labels (only link springs are added), so a posture's joint values carry over."""
    auto = [i for i, e in enumerate(chain.elements) if e.auto]
    if not auto:
        return chain
    wanted = ({i: int(segments) for i in auto} if not isinstance(segments, dict)
              else {i: int(segments.get(i, chain.elements[i].segments)) for i in auto})
    if all(wanted[i] == chain.elements[i].segments for i in auto):
        return chain
    key = ("link segments", tuple(sorted(wanted.items())))
    cached = chain.kernel_cache.get(key)
    if cached is None:
        base, calls, tool = chain.recipe
        b = ChainBuilder(chain.name, base)
        for i, (method, args, kwargs) in enumerate(calls):
            if i in wanted:
                kwargs = {**kwargs, "segments": wanted[i]}
            getattr(b, method)(*args, **kwargs)
        cached = b.build(tool=tool)  # its links have their number of segments (not "auto")
        chain.kernel_cache[key] = cached
    return cached


@dataclass(frozen=True, eq=False)
class RobotModel:
    """A manipulator's description, data only: one or more chains ending at one common tool point
    (a serial arm is one chain). The algorithms (:mod:`pkmstiff.posture`, :mod:`pkmstiff.stiffness`,
    :mod:`pkmstiff.loaded`) take one; :class:`pkmstiff.Robot` adds them as methods.

    Attributes
    ----------
    name : str
    chains : tuple of Chain
    units : dict, e.g. ``{"length": "mm", "force": "N"}`` (informative; ``"mass"`` where given)
    source : str or None, the file it was read from
    payload : PointMass or None, a mass fixed to the platform (point in the tool frame)
    """

    name: str
    chains: tuple
    units: dict = field(default_factory=lambda: {"length": "mm", "force": "N"})
    source: str | None = None
    #: a mass fixed to the platform (:class:`PointMass`; ``point`` its centre of mass in the tool
    #: frame), or None: a dead load under gravity (:mod:`pkmstiff.gravity`)
    payload: PointMass | None = None

    def __post_init__(self):
        if not isinstance(self.name, str):
            raise InputError(f"a robot name must be a string, got {short_repr(self.name)}",
                             argument="name")
        if isinstance(self.chains, Chain) or not isinstance(self.chains, (list, tuple)):
            raise InputError("chains must be a tuple of Chain (from ChainBuilder(...).build()), "
                             f"got {short_repr(self.chains)}", argument="chains")
        object.__setattr__(self, "chains", tuple(self.chains))
        wrong = [i for i, c in enumerate(self.chains) if not isinstance(c, Chain)]
        if wrong:
            raise InputError(f"chains[{wrong[0]}] is not a Chain (build chains with "
                             f"ChainBuilder(...).build()), got {short_repr(self.chains[wrong[0]])}",
                             argument="chains")
        if not self.chains:
            raise ModelError("a robot needs at least one chain", file=self.source)
        if self.payload is not None and not isinstance(self.payload, PointMass):
            raise InputError(f"payload must be a PointMass or None, got "
                             f"{short_repr(self.payload)}", argument="payload")
        names = [c.name for c in self.chains]
        seen, dup = set(), set()
        for n in names:  # linear in the number of chains
            (dup if n in seen else seen).add(n)
        if dup:
            raise ModelError(f"chain names must be unique; repeated: {', '.join(sorted(dup))}",
                             file=self.source)

    @functools.cached_property
    def kernel_pack(self) -> "RobotPack":
        """All chains' kernel arguments concatenated (:class:`RobotPack`), for the robot-level
        kernels (one compiled call for every chain); built once, on first use (the chains are
        immutable)."""
        return RobotPack.of(self)

    @functools.cached_property
    def kernel_cache(self) -> dict:
        """Values the backends derive from :attr:`kernel_pack` (the robot's spring factors), filled
        on first use, like :attr:`Chain.kernel_cache`; the robot itself never changes."""
        return {}

    @functools.cached_property
    def has_preloads(self) -> bool:
        """True if some spring of some chain has a preload (:attr:`SpringBlock.preload`): its
        postures are then assembled equilibria (:mod:`pkmstiff.preload`)."""
        return any(b.preload is not None for c in self.chains for b in c.springs)

    @functools.cached_property
    def has_joint_limits(self) -> bool:
        """True if some joint of some chain has limits (:attr:`Chain.joint_limits`); computed
        once, so that the postures of a robot without limits skip the limits check."""
        return any(len(c.limited) for c in self.chains)

    @functools.cached_property
    def length_scale(self) -> float:
        """A characteristic length of the robot (file length unit), used to weigh rotations against
        translations in rank decisions and solver tolerances: the largest chain size, at least 1.
        Computed once (the chains are immutable): it is read per chain in loops over chains."""
        return max([1.0] + [c.length_scale() for c in self.chains])

    def chain(self, name: str) -> Chain:
        """The chain called ``name``; an InputError (also a ValueError) listing the chains if none
        is."""
        for c in self.chains:
            if c.name == name:
                return c
        listed = ", ".join(repr(c.name) for c in self.chains[:12])
        more = f", ... ({len(self.chains)} chains)" if len(self.chains) > 12 else ""
        raise InputError(f"no chain named {short_repr(name)}; the robot's chains are "
                         f"{listed}{more}", argument="name")
