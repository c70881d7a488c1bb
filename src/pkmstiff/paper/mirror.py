"""The other hand: a robot file's dict reflected through the world plane y = z
(:func:`mirror_robot_dict`, ``pkmstiff paper --mirror``)."""

from __future__ import annotations

import copy
import math

import numpy as np

from .._util.checks import short_repr
from .._util.numbers import scalar
from ..errors import ModelError

__all__ = ["mirror_robot_dict"]

_SWAP = {"tx": "tx", "ty": "tz", "tz": "ty", "rx": "rx", "ry": "rz", "rz": "ry"}


def _angle_value(v):
    """A robot-file angle (number in rad or a 'deg'/'rad' string) in rad."""
    angle = scalar(v)
    if angle is None:
        raise ModelError(f"mirror: {short_repr(v)} is not an angle (a number in rad, or a string "
                         "such as '90deg' or '1.5rad')")
    return angle


def _mirror_transform(tr):
    """A TRANSFORM reflected through y = z: M T M with M the swap of y and z (translations along y
    and z swap, a rotation about x changes sign, about y becomes about z with the opposite angle)."""
    if tr is None:
        return None
    if isinstance(tr, list):
        return [_mirror_transform(t) for t in tr]
    if isinstance(tr, dict) and "matrix" in tr:
        T = np.array(tr["matrix"], dtype=float)
        P = np.diag([1.0, 1.0, 1.0, 1.0])[[0, 2, 1, 3]]
        return {"matrix": (P @ T @ P).tolist()}
    (key, value), = tr.items()
    if key[0] == "t":
        return {_SWAP[key]: value}
    return {_SWAP[key]: -_angle_value(value)}


def _mirror_point(com):
    """A centre of mass [x, y, z] (in its element's frame) of the mirror image: [x, z, y]."""
    if not isinstance(com, (list, tuple)) or len(com) != 3:
        raise ModelError(f"mirror: a centre of mass is [x, y, z], got {short_repr(com)}")
    return [com[0], com[2], com[1]]


def _mirror_spring(spring):
    """A spring entry (6x6 matrix, beam or multi-beam) of the mirror image."""
    s = copy.deepcopy(spring)
    for kind in ("stiffness", "compliance"):
        if kind in s:
            D = np.diag([1.0, 1.0, 1.0, -1.0, -1.0, -1.0])[[0, 2, 1, 3, 5, 4]]
            s[kind] = (D @ np.array(s[kind], dtype=float) @ D.T).tolist()
    if "beam" in s:
        s["beam"] = _mirror_beam(s["beam"])
    if "multibeam" in s:
        s["multibeam"] = [{"beam": _mirror_beam(it["beam"])} if "beam" in it
                          else {"fixed": _mirror_transform(it["fixed"])} for it in s["multibeam"]]
    if "file" in s:
        raise ModelError("mirror: a spring read from a file cannot be mirrored here")
    return s


def _mirror_beam(beam):
    """A beam of the mirror image: its section turned by ``90 deg - phi``."""
    # every section kind is symmetric about its own axes, so the mirror image of a section whose
    # axes are turned by phi from (y, z) is the section turned by 90 deg - phi
    b = dict(beam)
    b["rotation"] = math.pi / 2 - _angle_value(b.get("rotation", 0.0))
    return b


def mirror_robot_dict(data: dict) -> dict:
    """The mirror image of a robot file's dict, reflected through the world plane y = z.

    The reflection maps each chain onto a chain of right-handed frames (``M T M``, M the swap of
    y and z), so the result is an ordinary robot file: translations along y and z swap, rotations
    about y and z swap and change sign, joint axes swap, beam sections turn by ``90 deg - phi``,
    6x6 matrices transform as twists (``(v, w) -> (M v, -M w)``), parallelogram axes swap,
    centres of mass (``mass`` elements, ``payload``) swap y and z. Its
    compliance at ``M p`` is ``D C D^T``, ``D = blockdiag(M, -M)``: for the Orthoglide points
    (x = y = z) the paper's k_tran and k_rot blocks (diagonal and off-diagonal means) are the same,
    the force F is the same and the moment M changes sign. Used to check that the handedness of
    the examples is not determined by the paper's Tables 1-2 (``pkmstiff paper --mirror``).
    """
    out = copy.deepcopy(data)
    out["name"] = f"{data.get('name', 'robot')} (mirror image)"
    out["springs"] = {k: _mirror_spring(v) for k, v in data.get("springs", {}).items()}
    if isinstance(out.get("payload"), dict) and "com" in out["payload"]:
        out["payload"]["com"] = _mirror_point(out["payload"]["com"])
    done = {}
    for chain in out["chains"]:
        for key in ("base", "tool"):
            if key in chain:
                chain[key] = _mirror_transform(chain[key])
        els = chain["elements"]
        if id(els) in done:               # a YAML alias: mirror the shared list once
            chain["elements"] = done[id(els)]
            continue
        new = [_mirror_element(e) for e in els]
        done[id(els)] = new
        chain["elements"] = new
    return out


def _mirror_element(e) -> dict:
    """An element of the mirror image (a copy): fixed transforms reflected, joint and spring axes
    swapped, rotational initial values negated, parallelogram axes swapped."""
    e = copy.deepcopy(e)
    if "fixed" in e:
        e["fixed"] = _mirror_transform(e["fixed"])
    for key in ("actuator", "spring1"):
        if key in e:
            rot = e[key][0] == "r"
            e[key] = _SWAP[e[key]]
            if rot and "initial" in e:
                e["initial"] = -_angle_value(e["initial"])
    if "passive" in e:
        axes = e["passive"]
        e["passive"] = _SWAP[axes] if isinstance(axes, str) else [_SWAP[a] for a in axes]
        if "initial" in e:
            ini = e["initial"] if isinstance(e["initial"], list) else [e["initial"]]
            ax = [axes] if isinstance(axes, str) else axes
            ini = [-_angle_value(v) if a[0] == "r" else v for a, v in zip(ax, ini)]
            e["initial"] = ini if isinstance(e["initial"], list) else ini[0]
    if isinstance(e.get("mass"), dict) and "com" in e["mass"]:
        e["mass"]["com"] = _mirror_point(e["mass"]["com"])
    if "parallelogram" in e:
        e["parallelogram"]["axis"] = _SWAP[e["parallelogram"]["axis"]]
        if "initial" in e:
            e["initial"] = -_angle_value(e["initial"])
    return e
