"""The ``urdf`` element of a robot file: a URDF file's kinematic tree read with the standard
library's XML parser, and the chain between two of its links expanded into
:class:`~pkmstiff.model.ChainBuilder` calls.

Only the kinematics and the masses are read (``<link name>`` with its ``<inertial>``'s ``<mass
value>`` and ``<origin xyz>``, ``<joint>`` with its ``<parent>``, ``<child>``, ``<origin>``,
``<axis>``, ``<limit>`` and ``<mimic>``); meshes, inertia tensors and everything else are never
looked at or loaded. The URDF conventions (https://wiki.ros.org/urdf/XML/joint):

- a joint's ``<origin xyz rpy>`` is the child link's frame in the parent link's frame at joint
  value 0, ``R = Rz(yaw) Ry(pitch) Rx(roll)`` (fixed axes); missing values are 0;
- ``<axis xyz>`` is the joint axis in the child (joint) frame, default ``1 0 0``, normalised;
- ``revolute`` and ``prismatic`` joints have ``<limit lower upper>`` (rad or metres), ``continuous``
  joints none; ``fixed`` joints are constant transforms; ``floating`` and ``planar`` joints are not
  supported: an error where the chain between ``base`` and ``tip`` passes one (elsewhere in the
  tree they are read and left alone, as joints with ``<mimic>``);
- a link's ``<inertial><origin xyz>`` is its centre of mass in the link frame (metres; the
  ``rpy`` turns only the inertia tensor's axes), ``<mass value>`` its mass (kg).

The masses an element carries (:func:`carried_masses`): every link after ``base`` on the path,
the side branches hanging off those links (descendants not on the path, at joint value 0: a
gripper's fingers, sensor links) and everything below ``tip``; ``base`` and what hangs only off it
load no joint of the chain and are left out.
"""

from __future__ import annotations

import math
import xml.etree.ElementTree as ET
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .._util.checks import short_repr
from .._util.numbers import FLOAT, MAX_NUMBER_TEXT
from .._util.yamlio import read_bytes
from ..errors import RobotFileError
from .values import (MAX_LENGTH, _Where, _got, _known_keys, _label, _mapping, _names, _number,
                     _unknown_name)

URDF_KEYS = {"file", "base", "tip", "stiffness", "passive", "initial", "scale", "masses"}
MOVABLE = ("revolute", "continuous", "prismatic")
JOINT_TYPES = MOVABLE + ("fixed",)
#: read, so that a file with such a joint elsewhere in its tree serves, but refused on a chain
UNSUPPORTED = ("floating", "planar")
#: a joint axis within this distance of +x, +y or +z (after normalisation) is placed directly
#: about/along that axis; any other axis through a constant rotation (round-off of URDF axes
#: written to 6+ digits is far above this, so a written "0 0 1" is always exact)
AXIS_EXACT = 1e-12


@dataclass(frozen=True)
class UrdfJoint:
    """One ``<joint>`` of a URDF file.

    origin : (4, 4) the child frame in the parent frame at joint value 0 (URDF lengths, metres).
    axis : (3,) the unit joint axis in the child frame.
    limits : ``(lower, upper)`` (rad or metres) or None (continuous, fixed, or no ``<limit>``).
    """

    name: str
    type: str
    parent: str
    child: str
    origin: np.ndarray
    axis: np.ndarray
    limits: tuple | None
    mimic: str | None


@dataclass(frozen=True)
class UrdfTree:
    """The kinematic tree of a URDF file: its links and joints, each link's parent joint."""

    path: str
    name: str
    links: tuple
    joints: dict  # name -> UrdfJoint
    parent_joint: dict  # child link name -> UrdfJoint
    #: link name -> (``<mass value>`` text or None where the ``<inertial>`` has no ``<mass>``,
    #: ``<origin xyz>`` text or None), for the links with an ``<inertial>``; read by
    #: :meth:`inertial` only where a chain carries the link (a file read for its kinematics alone
    #: is not refused for its inertias)
    inertials: dict = field(default_factory=dict)

    def inertial(self, link: str):
        """``(mass (kg), centre of mass (3,) in the link frame, metres)`` of ``link``, or None
        where it has no ``<inertial>`` or a zero mass; ValueError naming the link for values that
        are not finite numbers, a negative mass or an ``<inertial>`` without ``<mass>``."""
        if link not in self.inertials:
            return None
        mass, xyz = self.inertials[link]
        where = f"link {_label(link)}: <inertial>"
        if mass is None:
            raise ValueError(f"{where} needs <mass value=\"...\"/> (kg)")
        m = float(_floats(mass, 1, f"{where} mass value", [0.0])[0])
        if m < 0:
            raise ValueError(f"{where} mass value must not be negative, got {m:g}")
        com = _floats(xyz, 3, f"{where} origin xyz", [0.0] * 3)
        return None if m == 0 else (m, com)

    def children(self) -> dict:
        """link name -> the joints whose parent it is (file order)."""
        out = {}
        for j in self.joints.values():
            out.setdefault(j.parent, []).append(j)
        return out

    def path_joints(self, base: str, tip: str) -> list:
        """The joints from link ``base`` down to link ``tip`` (base side first); ValueError with
        the reason where there is no such path."""
        joints, link = [], tip
        while link != base:
            joint = self.parent_joint.get(link)
            if joint is None:
                above = [tip] + [j.parent for j in reversed(joints)]
                raise ValueError(
                    f"no path from base {_label(base)} to tip {_label(tip)}: {_label(base)} is not "
                    f"an ancestor of {_label(tip)} (a chain runs from a parent link down to a "
                    f"child; the links above the tip are {_names(above[1:] or ['(none)'])}, up to "
                    f"the root {_label(link)})")
            joints.append(joint)
            link = joint.parent
        return joints[::-1]


# -- reading ---------------------------------------------------------------------------------------
def _floats(text, n: int, what: str, default) -> np.ndarray:
    if text is None:
        return np.array(default, dtype=float)
    parts = text.split()
    # decimal literals only: Python's float() also takes 'nan', 'infinity' and '1_0', which are
    # no URDF numbers
    values = None
    if len(parts) == n and all(len(p) <= MAX_NUMBER_TEXT and FLOAT.match(p) for p in parts):
        values = np.array([float(p) for p in parts])
    if values is None or not np.isfinite(values).all():
        raise ValueError(f"{what} must be {n} finite numbers separated by spaces, got "
                         f"{short_repr(text, 60)}")
    return values


def rpy_matrix(rpy) -> np.ndarray:
    """URDF's roll-pitch-yaw (rad) as a rotation matrix (3, 3): ``Rz(yaw) Ry(pitch) Rx(roll)``."""
    r, p, y = rpy
    cr, sr, cp, sp, cy, sy = math.cos(r), math.sin(r), math.cos(p), math.sin(p), math.cos(y), \
        math.sin(y)
    return np.array([[cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr],
                     [sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr],
                     [-sp, cp * sr, cp * cr]])


def _type_error(name: str, kind) -> str:
    extra = (" (pkmstiff models revolute, continuous, prismatic and fixed joints; write a "
             "floating or planar joint as passive or fixed elements)"
             if kind in UNSUPPORTED else "")
    return (f"joint {_label(name)}: unknown joint type {_got(kind)}; expected one of "
            f"{', '.join(JOINT_TYPES)}{extra}")


def _joint(node, ns: str = "") -> UrdfJoint:
    """One ``<joint>`` element; ``ns`` the ``{namespace}`` of the document's tags, if any."""
    name = node.get("name")
    if not name:
        raise ValueError("a <joint> has no name attribute")
    where = f"joint {_label(name)}"
    kind = node.get("type")
    if kind not in JOINT_TYPES + UNSUPPORTED:
        raise ValueError(_type_error(name, kind))
    links = {}
    for tag in ("parent", "child"):
        el = node.find(ns + tag)
        if el is None or not el.get("link"):
            raise ValueError(f"{where}: needs <{tag} link=\"...\"/>")
        links[tag] = el.get("link")
    origin = node.find(ns + "origin")
    xyz = _floats(None if origin is None else origin.get("xyz"), 3, f"{where}: origin xyz", [0] * 3)
    rpy = _floats(None if origin is None else origin.get("rpy"), 3, f"{where}: origin rpy", [0] * 3)
    T = np.eye(4)
    T[:3, :3], T[:3, 3] = rpy_matrix(rpy), xyz
    axis_el = node.find(ns + "axis")
    axis = _floats(None if axis_el is None else axis_el.get("xyz"), 3, f"{where}: axis xyz",
                   [1, 0, 0])
    # normalised through its largest component, so that neither 1e300 (whose norm overflows)
    # nor 1e-320 (whose squares underflow) is lost
    big = float(np.abs(axis).max())
    if kind in MOVABLE and not big > 0:
        raise ValueError(f"{where}: the joint axis is the zero vector")
    if big > 0:
        axis = axis / big
    norm = float(np.linalg.norm(axis))
    limits = None
    limit = node.find(ns + "limit")
    if kind in ("revolute", "prismatic") and limit is not None:
        lo = _floats(limit.get("lower"), 1, f"{where}: limit lower", [-np.inf])[0]
        hi = _floats(limit.get("upper"), 1, f"{where}: limit upper", [np.inf])[0]
        if not lo <= hi:
            raise ValueError(f"{where}: limit lower {lo:g} is above upper {hi:g}")
        limits = (float(lo), float(hi))
    mimic = node.find(ns + "mimic")
    return UrdfJoint(name, kind, links["parent"], links["child"], T,
                     axis / norm if norm > 0 else axis, limits,
                     None if mimic is None else (mimic.get("joint") or "?"))


def parse_urdf(text: str, path: str = "<string>") -> UrdfTree:
    """The kinematic tree of a URDF document ``text``; ValueError with the reason (a joint named)
    for XML that is not well formed, a link without a name, a joint with bad values or unknown
    type, a duplicated name, a joint naming an undefined link, a link with two parent joints, or
    a cycle of joints. Linear in the size of the document."""
    try:
        root = ET.fromstring(text)
    except ET.ParseError as exc:
        raise ValueError(f"not well-formed XML: {exc}") from None
    # a default namespace (<robot xmlns="...">) prefixes every tag with {...}, which URDF
    # parsers (urdfdom) ignore
    ns = root.tag[:-len("robot")] if root.tag.startswith("{") and root.tag.endswith("}robot") \
        else ""
    if root.tag != ns + "robot":
        raise ValueError(f"a URDF file's root element is <robot>, got <{root.tag[:40]}>")
    link_nodes = root.findall(ns + "link")
    links, seen, inertials = [el.get("name") for el in link_nodes], set(), {}
    for name, node in zip(links, link_nodes):
        if not name:
            raise ValueError(f"a <link> has no name attribute (<link> number {len(seen) + 1})")
        if name in seen:
            raise ValueError(f"link {_label(name)} is defined twice")
        seen.add(name)
        inertial = node.find(ns + "inertial")
        if inertial is not None:
            mass, origin = inertial.find(ns + "mass"), inertial.find(ns + "origin")
            inertials[name] = (None if mass is None else (mass.get("value") or ""),
                               None if origin is None else origin.get("xyz"))
    joints, parent_joint = {}, {}
    for node in root.findall(ns + "joint"):
        j = _joint(node, ns)
        if j.name in joints:
            raise ValueError(f"joint {_label(j.name)} is defined twice")
        for link in (j.parent, j.child):
            if link not in seen:
                raise ValueError(f"joint {_label(j.name)} names link {_label(link)}, which the "
                                 "file does not define")
        if j.child in parent_joint:
            raise ValueError(f"link {_label(j.child)} is the child of two joints, "
                             f"{_label(parent_joint[j.child].name)} and {_label(j.name)} "
                             "(a URDF is a tree)")
        joints[j.name], parent_joint[j.child] = j, j
    _check_acyclic(parent_joint)
    return UrdfTree(path, root.get("name") or "", tuple(links), joints, parent_joint, inertials)


def _check_acyclic(parent_joint: dict):
    """ValueError naming a joint of a cycle where following the parent links from some link never
    reaches a root (URDF is a tree; a joint whose parent is its child, or a loop of joints).
    Linear in the number of links: each is walked up once."""
    done = set()  # links known to lead up to a root
    for start in parent_joint:
        path, on_path, link = [], set(), start
        while link in parent_joint and link not in done:
            if link in on_path:
                cycle = [parent_joint[x].name for x in reversed(path[path.index(link):])]
                what = (f"joint {_label(cycle[0])} has link {_label(link)} as parent and child"
                        if len(cycle) == 1 else
                        f"the joints {_names(cycle)} form a cycle through link {_label(link)}")
                raise ValueError(f"{what} (a URDF is a tree: a loop cannot be closed in it; "
                                 "pkmstiff closes loops at the tool point of its chains)")
            path.append(link)
            on_path.add(link)
            link = parent_joint[link].parent
        done.update(path)


def read_urdf(path) -> UrdfTree:
    """Read the URDF file ``path`` (bounded, as every file pkmstiff reads); ValueError with the
    reason, or a RobotFileError naming the file when it cannot be read."""
    data = read_bytes(path, what="URDF file")
    try:
        text = data.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise ValueError(f"not UTF-8 text (byte {exc.start}); a URDF file is an XML text "
                         "file") from None
    return parse_urdf(text.lstrip("\ufeff"), str(path))  # a byte-order mark is not XML


# -- the element ---------------------------------------------------------------------------------
def _axis_op(axis: np.ndarray, prismatic: bool):
    """(pre-rotation (4, 4) or None, elementary axis name) placing a joint about/along the unit
    ``axis`` (3,) of the current frame: directly about +x, +y or +z, else about the local z of a
    constant frame ``R`` whose z is ``axis`` (followed by ``R^T`` to rotate back)."""
    kind = "t" if prismatic else "r"
    for i, name in enumerate("xyz"):
        e = np.zeros(3)
        e[i] = 1.0
        if np.linalg.norm(axis - e) <= AXIS_EXACT:
            return None, kind + name
    # R = [x y z] with z = axis, x the component of a coordinate axis far from it (|cos| < 0.9)
    # orthogonal to z: orthonormal to round-off for every axis, -z included
    h = np.array([1.0, 0.0, 0.0]) if abs(axis[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    x = h - (h @ axis) * axis
    x /= np.linalg.norm(x)
    T = np.eye(4)
    T[:3, :3] = np.column_stack([x, np.cross(axis, x), axis])
    return T, kind + "z"


def _scaled(T: np.ndarray, scale: float) -> np.ndarray:
    out = T.copy()
    out[:3, 3] *= scale
    return out


def _joint_names(value, tree, where: _Where, what: str) -> list:
    """``passive``: a list of joint names of ``tree``'s movable joints."""
    value = [] if value is None else value
    if not isinstance(value, list) or not all(isinstance(v, str) for v in value):
        raise where.error(f"{what} must be a list of joint names, got {_got(value)}")
    for v in value:
        if v not in tree.joints or tree.joints[v].type not in MOVABLE:
            movable = [n for n, j in tree.joints.items() if j.type in MOVABLE]
            raise where.error(_unknown_name(v, movable, "movable joint")
                              + f" of {_label(Path(tree.path).name)}")
    return value


def _joint_values(value, tree, where: _Where, what: str, *, positive: bool) -> dict:
    """``stiffness`` / ``initial``: {joint name: number} over movable joints of ``tree``."""
    value = _mapping({} if value is None else value, where, what)
    movable = [n for n, j in tree.joints.items() if j.type in MOVABLE]
    out = {}
    for name, v in value.items():
        wk = where.at(key=f"{where.key}.{name}")
        if name not in movable:
            raise wk.error(_unknown_name(name, movable, "movable joint")
                           + f" of {_label(Path(tree.path).name)}")
        out[name] = _number(v, wk, positive=positive, angle=tree.joints[name].type != "prismatic")
    return out


def _resolve(file, where: _Where) -> Path:
    if not isinstance(file, str) or not file:
        raise where.error(f"file must be the path of a URDF file (a string), got {_got(file)}")
    path = Path(file)
    if not path.is_absolute() and where.file:
        path = Path(where.file).parent / path
    return path


def _tree(value: dict, where: _Where) -> UrdfTree:
    wf = where.at(key="urdf.file")
    if "file" not in value:
        raise wf.error("urdf element needs file: PATH (relative to the robot file)")
    path = _resolve(value["file"], wf)
    try:
        return read_urdf(path)
    except RobotFileError as exc:
        raise wf.error(f"cannot read URDF file {_label(value['file'])}: "
                       f"{exc.reason.removeprefix('cannot read URDF file: ')}") from None
    except ValueError as exc:
        raise wf.error(f"URDF file {_label(value['file'])}: {exc}") from None


def urdf_element(builder, value, where: _Where, continued=()):
    """Expand ``urdf: {file, base, tip, stiffness, passive, initial, scale, masses}`` into
    ``builder``: for each joint from link ``base`` to link ``tip``, its origin as a constant
    transform, then (movable joints) an actuated joint with its ``stiffness``, or a passive joint
    when listed in ``passive``, about/along its axis, with the ``<limit>`` range as ``limits``;
    then, unless ``masses`` is false, the masses its child link carries (:func:`carried_masses`)
    as ``mass`` elements in that link's frame. Lengths (origins, prismatic joints and their
    limits, centres of mass) are multiplied by ``scale`` (default 1: the URDF's metres); masses
    stay in kg.

    ``continued`` : the raw ``urdf`` mappings of the chain's later elements; the links that one of
    the same file starting below this element's path carries are left to it (each mass counted
    once where a chain is several ``urdf`` elements of one tree).

    ``where`` is the element's place (its key ``urdf``); every error names the file, chain,
    element and key, and the joint or link."""
    value = _mapping(value, where, "urdf")
    _known_keys(value, URDF_KEYS, where, "urdf element")
    tree = _tree(value, where)
    src = _label(value["file"])
    for k in ("base", "tip"):
        link = value.get(k)
        if not isinstance(link, str) or link not in tree.links:
            raise where.at(key=f"urdf.{k}").error(_unknown_name(link, tree.links, "link")
                                                  + f" of {src}")
    base, tip = value["base"], value["tip"]
    try:
        joints = tree.path_joints(base, tip)
    except ValueError as exc:
        raise where.at(key="urdf.tip").error(f"URDF file {src}: {exc}") from None
    for j in joints:  # before the joints' values, which may name it
        if j.type in UNSUPPORTED:
            raise where.at(key="urdf.file").error(
                f"URDF file {src}, between {_label(base)} and {_label(tip)}: "
                f"{_type_error(j.name, j.type)}")
    scale = _number(value.get("scale", 1.0), where.at(key="urdf.scale"), positive=True)
    stiffness = _joint_values(value.get("stiffness"), tree, where.at(key="urdf.stiffness"),
                              "stiffness", positive=True)
    initial = _joint_values(value.get("initial"), tree, where.at(key="urdf.initial"), "initial",
                            positive=False)
    passive = _joint_names(value.get("passive"), tree, where.at(key="urdf.passive"), "passive")
    both = sorted(set(passive) & set(stiffness))
    if both:
        raise where.at(key="urdf.passive").error(
            f"joint {_label(both[0])} is listed under passive and has a stiffness; a joint is "
            "either actuated (with its stiffness) or passive")
    masses = value.get("masses", True)
    if not isinstance(masses, bool):
        raise where.at(key="urdf.masses").error(
            f"masses must be true (the links' <inertial> masses, the default) or false, got "
            f"{_got(masses)}")
    carried = {}
    if masses:
        exclude = _continued_links(tree, value, joints, continued, where)
        try:
            carried = carried_masses(tree, base, joints, exclude)
        except ValueError as exc:
            raise where.at(key="urdf.file").error(f"URDF file {src}: {exc}") from None
    for j in joints:
        _add_joint(builder, j, scale, stiffness, initial, passive,
                   where, f"{src} between {_label(base)} and {_label(tip)}")
        for label, m, com in carried.get(j.child, ()):
            c = com * scale
            if not np.abs(c).max() <= MAX_LENGTH:
                raise where.at(key="urdf.scale").error(
                    f"link {_label(label)} of {src}: its centre of mass times scale {scale:g} "
                    f"is beyond the largest length the model can square ({MAX_LENGTH:.4g})")
            builder.mass(m, c, name=label)


def carried_masses(tree: UrdfTree, base: str, joints, exclude=()) -> dict:
    """The masses that the chain of ``joints`` (from link ``base``, :meth:`UrdfTree.path_joints`)
    carries, per link of the path: ``{link: [(label, mass (kg), centre of mass (3,) in that
    link's frame, metres), ...]}``. A path link carries its own ``<inertial>`` and those of its
    side branches (the descendants not on the path, through their joints' origins at joint value
    0); the last one (the tip) all its descendants. Subtrees rooted at a link of ``exclude`` are
    left out; so are links without ``<inertial>`` or of zero mass. Linear in the tree's size."""
    path = [j.child for j in joints]
    on_path = set(path) | {base}
    children = tree.children()
    out = {}
    for link in path:
        items, stack = [], [(link, np.eye(4))]
        while stack:  # depth first, children in file order
            here, T = stack.pop()
            inertial = tree.inertial(here)
            if inertial is not None:
                items.append((here, inertial[0], T[:3, :3] @ inertial[1] + T[:3, 3]))
            for j in reversed(children.get(here, ())):
                if j.child not in on_path and j.child not in exclude:
                    stack.append((j.child, T @ j.origin))
        out[link] = items
    return out


def _continued_links(tree: UrdfTree, value: dict, joints, continued, where: _Where) -> set:
    """The first path links of the later ``urdf`` elements (raw mappings ``continued``) of the
    same file whose ``base`` this element carries (the tip, or a link below a path link): their
    subtrees are theirs. Malformed later elements are skipped here (their own reading reports
    them)."""
    path = {j.child for j in joints}
    out = set()
    try:
        mine = _resolve(value["file"], where).resolve()
    except (RobotFileError, OSError, RuntimeError):
        return out
    same = {}  # file text -> whether it is this element's file
    for later in continued:
        lb, lt, file = later.get("base"), later.get("tip"), later.get("file")
        if not (isinstance(lb, str) and isinstance(lt, str) and isinstance(file, str)
                and lb in tree.links and lt in tree.links):
            continue
        link = lb  # is lb on this element's path or below one of its links?
        while link not in path and link in tree.parent_joint:
            link = tree.parent_joint[link].parent
        if link not in path:
            continue
        if file not in same:
            try:
                same[file] = _resolve(file, where).resolve() == mine
            except (RobotFileError, OSError, RuntimeError):
                same[file] = False
        try:
            lj = tree.path_joints(lb, lt) if same[file] else []
        except ValueError:
            continue
        if lj:
            out.add(lj[0].child)
    return out


def _add_joint(builder, j: UrdfJoint, scale, stiffness, initial, passive, where, chain_text):
    origin = _scaled(j.origin, scale)
    if not np.abs(origin[:3, 3]).max() <= MAX_LENGTH:   # NaN, inf, or a square that overflows
        raise where.at(key="urdf.scale").error(
            f"joint {_label(j.name)} of {chain_text}: its origin xyz "
            f"{' '.join(f'{x:g}' for x in j.origin[:3, 3])} times scale {scale:g} is beyond "
            f"the largest length the model can square (sqrt(float64 max) = {MAX_LENGTH:.4g})")
    builder.fixed(origin)
    if j.type == "fixed":
        return
    if j.mimic is not None:
        raise where.at(key="urdf.tip").error(
            f"joint {_label(j.name)} of {chain_text} mimics joint {_label(j.mimic)} (<mimic>), "
            "which pkmstiff does not model; end the chain before it")
    if j.name not in passive and j.name not in stiffness:
        raise where.at(key="urdf.stiffness").error(
            f"joint {_label(j.name)} ({j.type}) of {chain_text} has no stiffness: give it under "
            f"stiffness: {{{j.name}: k}} (force/length or force*length/rad) or list it under "
            "passive")
    prismatic = j.type == "prismatic"
    lim = j.limits
    if lim is not None and prismatic:
        lim = (lim[0] * scale, lim[1] * scale)
    q0 = initial.get(j.name, 0.0)  # in the robot file's units, as the stiffness
    if lim is not None:
        q0 = min(max(q0, lim[0]), lim[1])  # a default start outside the range: its nearest end
    pre, axis = _axis_op(j.axis, prismatic)
    if pre is not None:
        builder.fixed(pre)
    if j.name in passive:
        builder.passive([axis], initial=[q0], name=j.name, limits=None if lim is None else [lim])
    else:
        builder.actuator(axis, stiffness[j.name], initial=q0, name=j.name, limits=lim)
    if pre is not None:
        post = np.eye(4)
        post[:3, :3] = pre[:3, :3].T
        builder.fixed(post)


def element_size(value) -> tuple:
    """(ops, variables, spring variables) a ``urdf`` element adds at most, from its raw data (the
    joints named under ``stiffness`` and ``passive``; the file is not read)."""
    if not isinstance(value, dict):
        return 0, 0, 0
    k = value.get("stiffness")
    p = value.get("passive")
    n_act = len(k) if isinstance(k, dict) else 0
    n_pas = len(p) if isinstance(p, list) else 0
    return n_act + n_pas, 2 * n_act + n_pas, n_act
