"""An independent frame-FEM reference of a robot file: OpenSees (openseespy), corotational beams.

It checks pkmstiff's loaded mode (docs/loaded-mode.md) with a model that shares nothing with the
virtual joint method but the robot description: the links are geometrically nonlinear
Euler-Bernoulli frame elements (OpenSees ``elasticBeamColumn`` with the ``Corotational``
transformation, exact for large rigid rotations and small strains), the joints are hinges whose
axes turn with the bodies, and the platform is moved by a prescribed displacement in load steps
with Newton's method.

Public functions (lengths in the robot file's unit, forces in its force unit, angles in rad; all
vectors in the world frame; wrenches (f, m) at the tool point, as in pkmstiff):

* ``solve(robot_dict, position, displacement, ...)`` -> ``FemResult``: the platform wrench under
  the prescribed displacement ``(dx, dy, dz, phi_x, phi_y, phi_z)`` of the unloaded pose
  ``(position, R0)`` and the translational block ``K^F[:3, :3]`` of the loaded stiffness (central
  differences, rotation held fixed).
* ``linear_stiffness(robot_dict, position, ...)`` -> the unloaded (linear) 6x6 stiffness.
* ``split_links(robot_dict, n)`` -> a robot dict whose beam links are split into ``n`` lumped
  segments (for pkmstiff; the FEM gives the same structure for the split and the plain dict).

How the robot file is mapped (the chain is walked element by element with its frames, joint values
from pkmstiff's inverse kinematics of ``position``):

* ``fixed: [..., {tx: L}]`` followed by ``spring: NAME``, NAME a ``beam`` of length L: the link is
  an elastic beam from the frame before the ``tx`` (its root) to the tip, ``elements_per_link``
  elements, E, G, A, Iy, Iz, J of the beam, local y, z = the frame's y, z turned by the beam's
  ``rotation``. Any other spring kind is refused (ValueError).
* Other ``fixed`` transforms are rigid: the frame moves, and a node needed at a new point of the
  current body is attached to the body's node by a rigid connection (``RIGID_LINKS``: OpenSees
  ``rigidLink beam`` constraints, exact but geometrically linear, used by the linear analysis; or
  stiff corotational elements, used by the nonlinear analysis, see ``RIGID_FACTOR``).
* ``actuator: tx|ty|tz`` on the base: a zero-length axial spring of the given stiffness between a
  fixed ground node and the carriage node, the carriage's other 5 dofs fixed. The axis must be a
  world axis (true for the examples; the actuated coordinate is locked at its unloaded IK value).
* ``passive: rx|ry|rz`` (or a list: a U joint, applied in order): each revolute joint is an axle, a
  short element of length ``ARM * (shortest link)`` along the joint axis, rigid in bending and
  extension and free in torsion (GJ = 0). Its two nodes lie on the joint axis, one on each body, so
  the axle's chord, hence the free rotation axis, follows both bodies under large rotations. The
  body before the joint holds the axle's first node (rigidly attached); the second node, at the
  joint centre, is the new body's node.
* The chains' last bodies are attached rigidly to one platform node at the tool point, whose 6
  dofs are prescribed (single-point constraints, linear in the load factor).

The wrench is the reaction at the platform node: the wrench that the outside must apply to the
platform to hold it at the displaced pose, so that in the linear case W = K t with K symmetric
positive definite (checked by the tests), the sign of pkmstiff's ``result.wrench``.
"""

from __future__ import annotations

import copy
import dataclasses

import numpy as np

import pkmstiff
from pkmstiff.links import sections as _sections
from pkmstiff.robotfile import parse_transform

try:  # openseespy needs Debian's libblas3 liblapack3 libgfortran5: an OSError when they are absent
    import openseespy.opensees as ops
    IMPORT_ERROR = None
except (ImportError, OSError) as exc:  # pragma: no cover - depends on the machine
    ops = None
    IMPORT_ERROR = exc

__all__ = ["FemResult", "solve", "linear_stiffness", "split_links", "IMPORT_ERROR"]

# "Rigid" parts in the nonlinear model (offsets, the joints' arms and axles) are elastic elements
# of stiffness k = RIGID_FACTOR times the largest axial stiffness E A / L of the robot's links,
# along and across their chord whatever their length (``_Model.stiff_element``). They add a
# compliance proportional to 1 / k: measured 0.12 / RIGID_FACTOR of the platform's, 1.2e-5 at
# 1e4; a stiffer choice adds round-off (the forces of a stiff element come from tiny changes of
# its length): the linear solve's asymmetry is 1e-8 at 1e4 and 1e-6 at 1e6. 1e4 keeps both well
# below the 1e-3 to 1e-1 errors the FEM is used to measure (test_frame_fem checks 1e-4).
RIGID_FACTOR = 1e4
# Length of each joint's axle and arm, as a fraction of the shortest beam link (any length works:
# the arm is rigid; a tenth keeps the arm's rigid-element compliance negligible).
ARM = 0.1
# Newton on the equilibrium stops when the norm of the displacement increment is below
# NEWTON_TOL times the robot's length scale (largest beam length): 1e-12 x 300 mm = 3e-10 mm, near
# the round-off floor of the stiff elements' forces (1e-5 N / 1e4 N/mm = 1e-9 mm), so the wrench
# is converged to ~1e-5 N (quadratic convergence: the error after the last step is far smaller).
NEWTON_TOL = 1e-12  # relative to the length scale: derived in the comment above
MAX_NEWTON = 25
# The central-difference step of the loaded stiffness, as a fraction of the longest link (see
# ``solve``): 0.046 mm for the Orthoglide.
STEP_FRACTION = 1.5e-4

_AXES = {"x": 0, "y": 1, "z": 2}


@dataclasses.dataclass(frozen=True)
class FemResult:
    """Result of ``solve``.

    wrench : (6,) reaction (f, m) at the tool point, world frame (force, force x length).
    stiffness : (3, 3) translational block K^F[:3, :3] of the loaded stiffness (force/length), or
        None when not asked for.
    columns : (6, 3) dW/d(dx, dy, dz) (the first three columns of K^F), or None.
    step : the central-difference step h (length).
    iterations : Newton iterations used by the final load step.
    """

    wrench: np.ndarray
    stiffness: np.ndarray | None
    columns: np.ndarray | None
    step: float
    iterations: int


# ---------------------------------------------------------------------------------------------
# robot-dict helpers


def _rot(axis: str, angle: float) -> np.ndarray:
    T = np.eye(4)
    i = _AXES[axis[1]]
    j, k = (i + 1) % 3, (i + 2) % 3
    c, s = np.cos(angle), np.sin(angle)
    T[j, j], T[j, k], T[k, j], T[k, k] = c, -s, s, c
    return T


def _trans(axis: str, value: float) -> np.ndarray:
    T = np.eye(4)
    T[_AXES[axis[1]], 3] = value
    return T


def _material(robot_dict, name) -> tuple:
    """(E, G) of a named material (force/length^2)."""
    m = robot_dict["materials"][name]
    E = float(m["E"])
    G = float(m["G"]) if "G" in m else E / (2 * (1 + float(m["nu"])))
    return E, G


def _beam_of(robot_dict, name):
    """The ``beam`` mapping of spring NAME, or ValueError for another kind."""
    spring = robot_dict.get("springs", {}).get(name)
    if not isinstance(spring, dict) or "beam" not in spring:
        raise ValueError(f"spring {name!r}: the FEM models only beam springs")
    if spring.get("scale", 1) != 1:
        raise ValueError(f"spring {name!r}: 'scale' has no frame-FEM meaning")
    beam = spring["beam"]
    if beam.get("model", "euler-bernoulli") != "euler-bernoulli":
        raise ValueError(f"spring {name!r}: only Euler-Bernoulli beams (elasticBeamColumn)")
    return beam


@dataclasses.dataclass(frozen=True)
class _BeamProps:
    """Elastic properties of a beam: E, G (force/length^2), A (length^2), Iy, Iz, J (length^4) in
    the section's own axes, and the section's turn ``rotation`` (rad) about the beam axis."""

    E: float
    G: float
    A: float
    Iy: float
    Iz: float
    J: float
    rotation: float


def _beam_props(robot_dict, beam) -> _BeamProps:
    (kind, params), = beam["section"].items()
    section = getattr(_sections, kind)(**params)
    E, G = _material(robot_dict, beam["material"])
    rotation = beam.get("rotation", 0.0)
    if isinstance(rotation, str):  # "30deg"
        rotation = np.radians(float(rotation.removesuffix("deg")))
    return _BeamProps(E, G, section.A, section.Iy, section.Iz, section.J, float(rotation))


def _link_length(value):
    """L when a ``fixed`` value ends with a lone ``{tx: L}``, with the transform before it."""
    ops_list = value if isinstance(value, list) else [value]
    last = ops_list[-1] if ops_list else None
    if isinstance(last, dict) and list(last) == ["tx"]:
        return float(last["tx"]), ops_list[:-1]
    return None, None


def _chain_items(robot_dict, chain):
    """The chain's elements as ('beam', root transform, props, L) / ('fixed', T) /
    ('actuator', axis, stiffness) / ('revolute', axis) items, U joints expanded."""
    items = []
    elements = chain["elements"]
    i = 0
    while i < len(elements):
        e = elements[i]
        if "fixed" in e:
            L, before = _link_length(e["fixed"])
            nxt = elements[i + 1] if i + 1 < len(elements) else {}
            if L is not None and "spring" in nxt:
                beam = _beam_of(robot_dict, nxt["spring"])
                if not np.isclose(float(beam["length"]), L, rtol=1e-9, atol=0):  # file digits
                    raise ValueError(f"beam {nxt['spring']!r} length {beam['length']} != tx {L}")
                items.append(("beam", parse_transform(before), _beam_props(robot_dict, beam), L))
                i += 2
                continue
            items.append(("fixed", parse_transform(e["fixed"])))
        elif "spring" in e:
            raise ValueError(f"spring {e['spring']!r} is not preceded by fixed {{tx: L}}")
        elif "actuator" in e:
            if e["actuator"] not in ("tx", "ty", "tz"):
                raise ValueError("only prismatic actuators")
            items.append(("actuator", e["actuator"], float(e["stiffness"])))
        elif "passive" in e:
            axes = e["passive"] if isinstance(e["passive"], list) else [e["passive"]]
            for axis in axes:
                if axis not in ("rx", "ry", "rz"):
                    raise ValueError(f"passive {axis}: only revolute joints")
                items.append(("revolute", axis))
        else:
            raise ValueError(f"element {e} is not modelled by the FEM")
        i += 1
    return items


# ---------------------------------------------------------------------------------------------
# the OpenSees model


class _Model:
    """Builds the OpenSees domain: nodes, elements, rigid connections.

    geometric : 'Corotational' (nonlinear) or 'Linear'.
    rigid_links : True for exact (linear) rigidLink constraints, False for stiff elements.
    rigid : the stiffness of the stiff elements (force/length).
    joints : "axle" (hinge axes that turn with the bodies) or "fixed-axes" (see ``_revolute``).
    """

    def __init__(self, geometric: str, rigid_links: bool, rigid: float, joints: str = "axle"):
        ops.wipe()
        ops.model("basic", "-ndm", 3, "-ndf", 6)
        self.geometric = geometric
        self.rigid_links = rigid_links
        self.rigid = rigid
        if joints not in ("axle", "fixed-axes"):
            raise ValueError(f"joints must be 'axle' or 'fixed-axes', got {joints!r}")
        self.joints = joints
        self.xyz = {}
        self.supported = []  # nodes with fixed dofs
        self._tags = {"node": 0, "ele": 0, "transf": 0, "mat": 0}

    def _next(self, kind):
        self._tags[kind] += 1
        return self._tags[kind]

    def node(self, p) -> int:
        tag = self._next("node")
        ops.node(tag, *map(float, p))
        self.xyz[tag] = np.asarray(p, float)
        return tag

    def _transf(self, vecxz) -> int:
        tag = self._next("transf")
        ops.geomTransf(self.geometric, tag, *map(float, vecxz))
        return tag

    def element(self, i, j, EA, EIy, EIz, GJ, vecxz):
        """An elastic frame element i -> j; local z in the plane of the chord and ``vecxz``."""
        ops.element("elasticBeamColumn", self._next("ele"), i, j, EA, 1.0, 1.0, GJ, EIy, EIz,
                    self._transf(vecxz))

    def stiff_element(self, i, j, torsion_free=False):
        """A "rigid" element i -> j: of stiffness ``self.rigid`` (force/length) along and across its
        chord (EA = k l, EI = k l^3 / 3, GJ = k l^3 / 3 for its length l, so that its end
        deflection under a force F is about F / k whatever its length); GJ = 0: an axle."""
        k = self.rigid
        l = float(np.linalg.norm(self.xyz[j] - self.xyz[i]))
        EI = k * l**3 / 3
        self.element(i, j, k * l, EI, EI, 0.0 if torsion_free else EI,
                     _perpendicular(self.xyz[j] - self.xyz[i]))

    def attach(self, anchor, p) -> int:
        """A new node at p, rigidly attached to the body node ``anchor``."""
        tag = self.node(p)
        if self.rigid_links:
            ops.rigidLink("beam", anchor, tag)
        else:
            self.stiff_element(anchor, tag)
        return tag

    def hinge(self, i, j, axis_world, arm):
        """Zero-length hinge between coincident nodes: rigid (stiffness ``rigid``, and
        ``rigid arm^2`` for rotations) but for the rotation about ``axis_world``."""
        mats = []
        for stiffness in (self.rigid,) * 3 + (self.rigid * arm**2,) * 2:
            mats.append(self._next("mat"))
            ops.uniaxialMaterial("Elastic", mats[-1], float(stiffness))
        ops.element("zeroLength", self._next("ele"), i, j, "-mat", *mats, "-dir", 1, 2, 3, 5, 6,
                    "-orient", *axis_world, *_perpendicular(axis_world))

    def spring(self, i, j, axis_world, k):
        """A zero-length axial spring of stiffness k between coincident nodes i, j."""
        mat = self._next("mat")
        ops.uniaxialMaterial("Elastic", mat, float(k))
        ops.element("zeroLength", self._next("ele"), i, j, "-mat", mat, "-dir", 1,
                    "-orient", *axis_world, *_perpendicular(axis_world))


def _perpendicular(x) -> np.ndarray:
    """A unit vector perpendicular to x (for element orientations that do not matter)."""
    x = np.asarray(x, float) / np.linalg.norm(x)
    e = np.eye(3)[np.argmin(np.abs(x))]
    v = e - (e @ x) * x
    return v / np.linalg.norm(v)


def _rigid_stiffness(items_by_chain, factor) -> float:
    """The stiffness (force/length) of the "rigid" elements: ``factor`` times the largest axial
    stiffness E A / L of the robot's beam links."""
    return factor * max(it[2].E * it[2].A / it[3] for items in items_by_chain
                              for it in items if it[0] == "beam")


def _build_chain(model, items, base, tool, q_act, q_pas, platform, n_el, arm):
    """Walk one chain from its base: nodes, beams, joints; attach its end to ``platform``.

    Returns the world frame reached at the chain's end (4x4), to check that it is the tool pose.
    """
    T = np.array(base, float)
    anchor = None  # the current body's node; None: the ground
    q_act, q_pas = list(q_act), list(q_pas)
    for item in items:
        kind = item[0]
        if kind == "fixed":
            T = T @ item[1]
        elif kind == "actuator":
            if anchor is not None:
                raise ValueError("an actuator must be the first moving element (on the base)")
            axis_local, k = item[1], item[2]
            T = T @ _trans(axis_local, q_act.pop(0))
            axis = T[:3, _AXES[axis_local[1]]]
            j = int(np.argmax(np.abs(axis)))
            if not np.isclose(abs(axis[j]), 1.0, atol=1e-12):  # eps x a few rotation products
                raise ValueError("the FEM needs actuator axes along world axes")
            ground, anchor = model.node(T[:3, 3]), model.node(T[:3, 3])
            ops.fix(ground, 1, 1, 1, 1, 1, 1)
            ops.fix(anchor, *[0 if d == j else 1 for d in range(6)])
            model.supported += [ground, anchor]
            model.spring(ground, anchor, axis, k)
        elif kind == "beam":
            root_T, props, L = T @ item[1], item[2], item[3]
            root = _node_at(model, anchor, root_T[:3, 3])
            anchor = _beam(model, root, root_T, props, L, n_el)
            T = root_T @ _trans("tx", L)
        elif kind == "revolute":
            anchor = _revolute(model, _require(anchor), T[:3, 3], T[:3, _AXES[item[1][1]]], arm)
            T = T @ _rot(item[1], q_pas.pop(0))
    if q_act or q_pas:
        raise ValueError("joint values left over: the posture does not match the chain")
    T = T @ np.asarray(tool, float)
    _to_platform(model, _require(anchor), platform)
    return T


def _revolute(model, anchor, centre, axis, arm) -> int:
    """A revolute joint about ``axis`` (world, unit) through ``centre`` from the body of node
    ``anchor``; returns the new body's node (at the centre).

    model.joints == "axle": an axle element from centre + arm axis (attached to the old body) to
    the centre, free in torsion: its axis turns with both bodies. "fixed-axes" (a diagnostic of
    the wrong model): a zeroLength element at the centre, rigid but about the axis, whose axes
    stay fixed in space (OpenSees zeroLength elements are geometrically linear).
    """
    if model.joints == "axle":
        outer = model.attach(anchor, centre + arm * axis)
        node = model.node(centre)
        model.stiff_element(outer, node, torsion_free=True)
        return node
    inner = _node_at(model, anchor, centre)
    node = model.node(centre)
    model.hinge(inner, node, axis, arm)
    return node


def _require(anchor):
    if anchor is None:
        raise ValueError("a joint or the tool on the ground: the chain has no actuator")
    return anchor


def _node_at(model, anchor, p) -> int:
    """The body's node when it is at p, else a new node at p rigidly attached to it."""
    anchor = _require(anchor)
    if np.linalg.norm(model.xyz[anchor] - p) <= 1e-12 * max(1.0, np.linalg.norm(p)):  # eps x products
        return anchor
    return model.attach(anchor, p)


def _beam(model, root, frame, props: _BeamProps, L, n_el) -> int:
    """n_el elastic elements along the frame's x from node ``root``; returns the tip node."""
    c, s = np.cos(props.rotation), np.sin(props.rotation)
    z_section = -s * frame[:3, 1] + c * frame[:3, 2]  # the section's own z' axis (world)
    x = frame[:3, 0]
    i = root
    for k in range(1, n_el + 1):
        j = model.node(frame[:3, 3] + (k * L / n_el) * x)
        model.element(i, j, props.E * props.A, props.E * props.Iy, props.E * props.Iz,
                      props.G * props.J, z_section)
        i = j
    return i


def _to_platform(model, anchor, platform):
    """Attach the chain's last body rigidly to the platform node."""
    gap = np.linalg.norm(model.xyz[anchor] - model.xyz[platform])
    if gap == 0:
        ops.equalDOF(platform, anchor, 1, 2, 3, 4, 5, 6)
    elif model.rigid_links:
        ops.rigidLink("beam", platform, anchor)  # the platform retains: it is shared and prescribed
    else:
        model.stiff_element(anchor, platform)


@dataclasses.dataclass
class _Setup:
    model: _Model
    platform: int
    pose: np.ndarray  # unloaded tool frame, 4x4


def _build(robot_dict, position, *, elements_per_link, geometric, rigid_links, rigid_factor,
           joints="axle", source=None):
    robot = pkmstiff.robot_from_dict(robot_dict, source)
    posture = robot.posture(np.asarray(position, float))
    if not bool(np.all(posture.reachable)):
        raise ValueError(f"position {position} is not reachable")
    chains = robot_dict["chains"]
    items = [_chain_items(robot_dict, c) for c in chains]
    lengths = [it[3] for its in items for it in its if it[0] == "beam"]
    model = _Model(geometric, rigid_links, _rigid_stiffness(items, rigid_factor), joints)
    pose = np.eye(4)
    pose[:3, 3] = np.asarray(position, float)
    platform = model.node(pose[:3, 3])
    for chain, its in zip(chains, items):
        name = chain["name"]
        end = _build_chain(model, its, parse_transform(chain.get("base")),
                           parse_transform(chain.get("tool")), np.ravel(posture.actuated(name)),
                           np.ravel(posture.passive(name)), platform, elements_per_link,
                           ARM * min(lengths))
        if not np.allclose(end, pose, atol=1e-7 * max(lengths)):
            raise ValueError(f"chain {name} ends at\n{end}\nnot at the tool pose\n{pose}")
    return _Setup(model, platform, pose), max(lengths)


def _analysis(tol, algorithm="Newton"):
    ops.constraints("Transformation")
    ops.numberer("RCM")
    ops.system("UmfPack")
    ops.test("NormDispIncr", tol, MAX_NEWTON, 0)
    ops.algorithm(algorithm)


def _prescribe(platform, schedule):
    """The platform's 6 dofs follow ``schedule`` (steps x 6) at pseudo-times 1, 2, ...: one
    single-point constraint of value 1 per dof, scaled by a Path series (value 0 at time 0)."""
    times = list(range(len(schedule) + 1))
    for dof in range(6):
        values = [0.0] + [float(v) for v in schedule[:, dof]]
        ops.timeSeries("Path", dof + 1, "-time", *times, "-values", *values)
        ops.pattern("Plain", dof + 1, dof + 1)
        ops.sp(platform, dof + 1, 1.0)


def _step(max_halvings=10) -> int:
    """Advance the pseudo-time by 1 (the next row of the schedule); returns the Newton iterations
    of the last increment. An increment whose Newton iterations fail (OpenSees then reverts the
    domain to the last converged state) is halved, up to ``max_halvings`` times; the rest of the
    unit is then done in increments of the reduced size."""
    target = round(ops.getTime()) + 1
    dt, halvings = 1.0, 0
    while ops.getTime() < target - 1e-9:  # OpenSees' time sums the increments: eps x steps
        dt = min(dt, target - ops.getTime())
        ops.integrator("LoadControl", dt)
        if ops.analyze(1) == 0:
            continue
        halvings += 1
        if halvings > max_halvings:
            raise RuntimeError(f"OpenSees: no convergence after {max_halvings} halvings")
        dt /= 2
    iterations = ops.testIter()
    ops.reactions()
    return iterations


def _platform_reaction(setup) -> np.ndarray:
    """The platform node's reaction (f, m) (6,): the wrench the outside applies to hold it. Only
    element forces count: zero when the chains reach the platform through rigidLink constraints."""
    return np.array(ops.nodeReaction(setup.platform), float)


def _support_wrench(setup, deformed=True) -> np.ndarray:
    """Minus the sum of the supports' reactions, moved to the platform node: by the equilibrium of
    the whole structure, the wrench on the platform (6,), also through rigid-link constraints.
    deformed : take the moment arms in the current configuration (nonlinear analysis)."""
    model = setup.model
    def where(tag):
        return model.xyz[tag] + (np.array(ops.nodeDisp(tag)[:3]) if deformed else 0.0)
    p = where(setup.platform)
    total = np.zeros(6)
    for tag in model.supported:
        r = np.array(ops.nodeReaction(tag), float)
        total[:3] += r[:3]
        total[3:] += r[3:] + np.cross(where(tag) - p, r[:3])
    return -total


def solve(robot_dict, position, displacement, *, elements_per_link=32, steps=10, stiffness=True,
          step=None, rigid_factor=None, joints="axle", source=None) -> FemResult:
    """Equilibrium of the nonlinear frame FEM under a prescribed platform displacement.

    robot_dict : a robot file's mapping (``pkmstiff.robotfile.read_robot_dict``); beam links only.
    position : (3,) unloaded tool point (length), rotation the identity (as ``robot.posture``).
    displacement : (6,) (dx, dy, dz, phi_x, phi_y, phi_z): the platform moves to
        (position + dp, exp([phi]x)); applied in ``steps`` equal load steps (Newton in each).
    elements_per_link : corotational elements per beam link.
    stiffness : also compute K^F[:3, :3] by central differences of the wrench under extra
        translations +-h along x, y, z from the loaded pose, rotation held at phi.
    step : h (length); default STEP_FRACTION * L, L the longest link. The relative error of the
        differences is about e_u / h + h^2 / (6 l^2): e_u the wrench's error as a displacement
        (the Newton tolerance NEWTON_TOL L = 3e-10 mm, and the stiff elements' round-off, about
        1e-5 N over a stiffness >= 1e3 N/mm: 1e-8 mm), l the length over which K^F changes by
        its own size (it changes by 30 % over 5 mm at Q2: l ~ 10 mm). The optimum
        (3 e_u l^2)^(1/3) is 0.01 mm; the default is 0.046 mm (L = 310 mm). Measured (5 mm at
        Q2, 0.5 mm at Q1): h/4 changes the compliance by 3e-6 (noise) and 4h by 1e-5 (16x the
        truncation), so the error at h is about 1e-6, well below the 1e-4 the FEM is used to.
    source : the robot file's path (for relative ``file`` references; beams need none).
    """
    displacement = np.asarray(displacement, float).reshape(6)
    setup, L = _build(robot_dict, position, elements_per_link=elements_per_link,
                      geometric="Corotational", rigid_links=False,
                      rigid_factor=RIGID_FACTOR if rigid_factor is None else rigid_factor,
                      joints=joints, source=source)
    h = STEP_FRACTION * L if step is None else float(step)
    s = np.arange(1, steps + 1)[:, None] / steps
    schedule = [s * displacement]
    if stiffness:
        for axis in range(3):
            for sign in (1.0, -1.0):
                row = displacement.copy()
                row[axis] += sign * h
                schedule.append(row[None])
    schedule = np.concatenate(schedule)
    _prescribe(setup.platform, schedule)
    _analysis(NEWTON_TOL * L)
    ops.integrator("LoadControl", 1.0)
    ops.analysis("Static")
    wrenches, iterations = [], 0
    for _ in range(len(schedule)):
        it = _step()
        wrenches.append(_platform_reaction(setup))
        iterations = it if len(wrenches) == steps else iterations
    ops.wipe()
    wrench = wrenches[steps - 1]
    if not stiffness:
        return FemResult(wrench, None, None, h, iterations)
    plus, minus = np.array(wrenches[steps::2]), np.array(wrenches[steps + 1::2])
    columns = ((plus - minus) / (2 * h)).T  # (6, 3): column j is dW/d(dp_j)
    return FemResult(wrench, columns[:3, :3], columns, h, iterations)


def linear_stiffness(robot_dict, position, *, elements_per_link=1, rigid_links=True,
                     rigid_factor=1e3, extrapolate=True, source=None) -> np.ndarray:
    """The unloaded (linear) stiffness (6x6) of the frame FEM at the tool point, world frame, in
    pkmstiff's units (force/length, force/rad, force length/rad): the wrenches of unit platform
    displacements, linear geometry.

    rigid_links : True: exact rigid offsets (rigidLink constraints; the joints' axles stay stiff
        elements); False: the stiff elements of the nonlinear model everywhere.
    rigid_factor : the stiff elements' stiffness, times the largest link's E A / L.
    extrapolate : the stiff elements add a compliance proportional to 1 / rigid_factor (measured:
        0.05 / rigid_factor with rigid links, 0.12 / rigid_factor without, relative), while their
        round-off grows with it (1e-8 relative at 1e4, 1e-6 at 1e6); so the compliance is
        computed at rigid_factor and 2 rigid_factor and extrapolated to infinite rigidity
        (Richardson, C = 2 C(2R) - C(R)), leaving (0.1 / R)^2 ~ 1e-8 and the round-off (1e-9).
    elements_per_link : Euler-Bernoulli elements are exact for end loads: one is exact.
    """
    def compliance(factor):
        setup, L = _build(robot_dict, position, elements_per_link=elements_per_link,
                          geometric="Linear", rigid_links=rigid_links, rigid_factor=factor,
                          source=source)
        _prescribe(setup.platform, np.eye(6))
        _analysis(NEWTON_TOL * L, algorithm="Linear")
        ops.integrator("LoadControl", 1.0)
        ops.analysis("Static")
        columns = []
        for _ in range(6):
            _step()
            columns.append(_support_wrench(setup, deformed=False))
        ops.wipe()
        return np.linalg.inv(np.array(columns).T)

    C = compliance(rigid_factor)
    if extrapolate:
        C = 2 * compliance(2 * rigid_factor) - C
    return np.linalg.inv(C)


# ---------------------------------------------------------------------------------------------
# hand-split links for pkmstiff


def split_links(robot_dict, n: int) -> dict:
    """A copy of ``robot_dict`` whose beam links are split into n lumped segments.

    Each ``fixed: [..., {tx: L}]`` + ``spring: NAME`` (NAME a beam of length L) becomes
    ``fixed: [..., {tx: L/n}]`` + ``spring: NAME_n``, then n-1 times ``fixed: {tx: L/n}`` +
    ``spring: NAME_n``, NAME_n the same beam with length L/n (the other transforms of the
    ``fixed`` value stay before the first segment). Other elements are kept.
    """
    if not (isinstance(n, int) and n >= 1):
        raise ValueError("n must be a positive integer")
    data = copy.deepcopy(robot_dict)
    springs = data.setdefault("springs", {})
    for chain in data["chains"]:
        chain["elements"] = _split_elements(chain["elements"], springs, n)
    return data


def _split_elements(elements, springs, n):
    out = []
    i = 0
    while i < len(elements):
        e = elements[i]
        nxt = elements[i + 1] if i + 1 < len(elements) else {}
        L, before = _link_length(e["fixed"]) if "fixed" in e else (None, None)
        spring = springs.get(nxt.get("spring")) if "spring" in nxt else None
        if L is not None and isinstance(spring, dict) and "beam" in spring \
                and np.isclose(float(spring["beam"]["length"]), L, rtol=1e-9, atol=0):  # digits
            name = f"{nxt['spring']}_{n}"
            piece = copy.deepcopy(spring)
            piece["beam"]["length"] = L / n
            springs[name] = piece
            out.append({"fixed": [*before, {"tx": L / n}]})
            out.append({"spring": name})
            for _ in range(n - 1):
                out += [{"fixed": {"tx": L / n}}, {"spring": name}]
            i += 2
            continue
        out.append(copy.deepcopy(e))
        i += 1
    return out
