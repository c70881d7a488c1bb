"""One robot of an identification as a function of the parameters: parameter values -> robot
dict -> robot -> model compliances or displacements at the measured poses -> the weighted
relative residuals of its measurements."""

from __future__ import annotations

import copy

import numpy as np

from ..errors import MeasurementError, ModelError, SingularStiffnessError
from ..robotdict import parse_path
from .places import locate, mirror

__all__ = ["Problem"]


def _geometry_key(robot):
    """What a robot's posture depends on: each chain's geometry (bytes of its arrays)."""
    return tuple((c.constants.tobytes(), c.op_axes.tobytes(), c.incidence.tobytes(),
                  c.initial.tobytes()) for c in robot.chains)


class Problem:
    """One robot of a fit: parameter values -> robot -> predictions -> residual vector.

    ``entries[i]`` lists the (path, factor) places of parameter i in this robot's dict (empty where
    the parameter does not apply to it); the number at a place is factor * value. ``label`` names
    the robot in messages (None for a fit of one robot)."""

    def __init__(self, data, source, params, entries, values0, measurements, label=None):
        self.data = copy.deepcopy(data)  # a working copy; deepcopy keeps aliases shared
        self.source = source
        self.label = label
        self.params = params
        self.slots = self._slots(params, entries)
        self.measurements = measurements
        self.positions = np.array([m.position for m in measurements])
        self.rotations = np.array([m.rotation for m in measurements])
        self.need_C = [i for i, m in enumerate(measurements)
                       if m.kind == "compliance" or not m.loaded]
        self.loaded_groups = {}
        for i, m in enumerate(measurements):
            if m.kind == "load" and m.loaded:
                self.loaded_groups.setdefault(m.steps, []).append(i)
        self._posture_cache = None
        self.L = None
        self.set(values0)

    def _slots(self, params, entries) -> list:
        """Per parameter, the (container, key, factor) of each number it sets in the working
        dict (a symmetric matrix entry's partner included); two parameters that address one
        value (through a YAML alias or the mirror) are an error."""
        source, out, seen = self.source, [], {}
        for i, (par, here) in enumerate(zip(params, entries)):
            slots = []
            for path, factor in here:
                container, key = locate(self.data, path, file=source)
                tokens = parse_path(path)
                places = [(container, key)]
                partner = mirror(tokens, self.data, source)
                if partner is not None:
                    places.append(partner)
                for c, k in places:
                    address = (id(c), k)
                    if address in seen and seen[address][0] != i:
                        other = seen[address][1]
                        raise ModelError(
                            f"parameters {params[seen[address][0]].label!r} ({other}) and "
                            f"{par.label!r} ({path}) address the same value (a YAML alias shares "
                            "it, or a symmetric matrix entry mirrors it): list it once",
                            file=source, key=path)
                    seen[address] = (i, path)
                slots.extend((c, k, factor) for c, k in places)
            out.append(slots)
        return out

    def set(self, values):
        """Write parameter values (n,) into the working dict (factor * value at each place)."""
        for slots, v in zip(self.slots, values):
            for c, k, factor in slots:
                c[k] = factor * float(v)

    def robot(self, values):
        """The Robot of the working dict at parameter values (n,)."""
        from ..robotfile import robot_from_dict

        self.set(values)
        return robot_from_dict(self.data, source=self.source)

    def predict(self, values):
        """(robot, per-measurement model output: (6, 6) compliance or (6,) displacement)."""
        robot = self.robot(values)
        if self.L is None:
            self.L = robot.length_scale
        posture = self._posture(robot)
        out = [None] * len(self.measurements)
        if self.need_C:
            self._unloaded(robot, posture, out)
        for steps, idx in self.loaded_groups.items():
            self._loaded(robot, posture, steps, np.array(idx), out)
        return robot, out

    def _posture(self, robot):
        """The measured poses' Posture of ``robot``: solved once per geometry (parameters that
        change only stiffness keep the solved posture, rebound to the new robot)."""
        from ..posture import Posture

        key = _geometry_key(robot)
        cache = self._posture_cache
        if cache is not None and cache[0] == key:
            old = cache[1]
            return Posture(robot, old.position, old.rotation, old.variables, old.residual,
                           old.iterations, old.reachable, old.batch_shape)
        posture = robot.posture(self.positions, self.rotations, rotation_form="rotvec",
                                tol=1e-12 * robot.length_scale)
        self._posture_cache = (key, posture)
        return posture

    def _unloaded(self, robot, posture, out) -> None:
        """Fill ``out`` at the measurements that use the unloaded compliance C: C itself
        (compliance measurements) or C w (load measurements without ``loaded``)."""
        result = robot.stiffness(posture)
        for i in self.need_C:
            if result.singular[i]:
                m = self.measurements[i]
                robot_name = f"robot {self.label!r}, " if self.label else ""
                raise SingularStiffnessError(
                    f"{robot_name}measurement {m.name!r} at {m.position.tolist()}: the robot's "
                    f"stiffness is singular there (rank {int(result.rank[i])})", indices=[i])
        C = result.compliance_masked().data
        for i in self.need_C:
            m = self.measurements[i]
            out[i] = C[i] if m.kind == "compliance" else C[i] @ m.wrench

    def _loaded(self, robot, posture, steps, idx, out) -> None:
        """Fill ``out`` at the load measurements ``idx`` (all with ``steps`` load steps) with the
        displacements of the loaded equilibrium."""
        from ..posture import Posture

        sub = Posture(robot, posture.position[idx], posture.rotation[idx],
                      tuple(v[idx] for v in posture.variables), posture.residual[idx],
                      posture.iterations, posture.reachable[idx], (len(idx),))
        W = np.array([self.measurements[i].wrench for i in idx])
        loaded = robot.loaded(sub, wrench=W, steps=steps)
        for i, d in zip(idx, loaded.displacement.reshape(-1, 6)):
            out[i] = d

    def _load_scale(self, m):
        """(6,) divisor of a load measurement's residuals (see LoadMeasurement.sigma)."""
        if m.sigma is not None:
            return m.sigma
        D = np.array([1.0, 1.0, 1.0, self.L, self.L, self.L])
        norm = float(np.linalg.norm((D * np.nan_to_num(m.displacement))[m.mask]))
        if norm == 0:
            robot_name = f"robot {self.label!r}, " if self.label else ""
            raise MeasurementError(f"{robot_name}measurement {m.name!r}: the measured displacement "
                                   "is zero, so it cannot scale relative residuals; give sigma")
        return norm / D

    def pieces(self, outputs):
        """Per measurement: (weighted relative residual entries, unweighted, block labels)."""
        res = []
        for m, model in zip(self.measurements, outputs):
            if m.kind == "compliance":
                i, j = m.entries
                rel = (model[i, j] - m.compliance[i, j]) / m.scale[i, j]
                labels = np.where((i < 3) & (j < 3), "translational",
                                  np.where((i >= 3) & (j >= 3), "rotational", "coupling"))
            else:
                scale = self._load_scale(m)
                rel = ((model - m.displacement) / scale)[m.mask]
                labels = np.array(["translation"] * 3 + ["rotation"] * 3)[m.mask]
            res.append((m.weight * rel, rel, labels))
        return res

    def residuals(self, values):
        """The weighted relative residuals of this robot's measurements at parameter values."""
        _, outputs = self.predict(values)
        return np.concatenate([p[0] for p in self.pieces(outputs)])
