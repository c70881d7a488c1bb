"""A robot's chains packed as the arguments of the robot-level compiled kernels (one call for
every chain): :class:`RobotPack`, built once per robot by
:attr:`pkmstiff.model.RobotModel.kernel_pack`."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from . import _numerics as nx

__all__ = ["PACK_COLUMNS", "RobotPack"]


#: columns of :attr:`RobotPack.offsets`: where each chain's entries start in the concatenated arrays
PACK_COLUMNS = ("ops", "consts", "terms", "vars", "theta", "passive", "unknown")


@dataclass(frozen=True, eq=False)
class RobotPack:
    """A robot's chains as one set of kernel arguments: each chain's :attr:`Chain.kernel_pack`
    and index arrays concatenated, the chain variables of one posture as one flat vector.

    ``arrays`` is the tuple the robot-level kernels take, in this order: ``offsets``
    (n_chain + 1, 7) int64, the cumulative starts of each chain's entries (columns
    :data:`PACK_COLUMNS`: ops, constants (n_ops + 1 per chain), incidence triplets, variables,
    springs, passive joints, IK unknowns); ``axes``, ``consts``, ``moves``, ``top``, ``tvar``,
    ``tcoef`` (the chains' kernel packs, chain-local indices); ``theta``, ``passive``,
    ``unknown`` (chain-local variable indices); ``col`` (n_vars total,) the variable scale of
    :func:`pkmstiff._numerics.variable_scale` at the robot's length scale; ``D`` (6,) its twist
    scale. Also: ``start`` (n_vars total,) every chain's starting values (``initial``, springs
    at :attr:`~pkmstiff.model.Chain.preload_deflection`), ``revolute`` (n_vars total,) bool, ``var_slices`` (a slice per chain into the flat
    vector), ``n_passive`` (n_chain,) each chain's number of passive joints, ``n_vars`` and
    ``n_ops`` the totals, ``posture_dependent`` (whether some chain has a posture-dependent spring).
    """

    arrays: tuple
    start: np.ndarray
    revolute: np.ndarray
    var_slices: tuple
    n_passive: np.ndarray
    n_vars: int
    n_ops: int
    posture_dependent: bool

    @classmethod
    def of(cls, robot) -> "RobotPack":
        L = robot.length_scale
        chains = robot.chains
        sizes = np.array([[c.n_ops, c.n_ops + 1, len(c.kernel_pack[3]), c.n_vars, len(c.theta),
                           len(c.passive), len(c.ik_unknowns)] for c in chains], dtype=np.int64)
        offsets = np.zeros((len(chains) + 1, len(PACK_COLUMNS)), dtype=np.int64)
        offsets[1:] = np.cumsum(sizes, axis=0)
        packs = [c.kernel_pack for c in chains]

        def cat(parts, dtype):
            return np.ascontiguousarray(np.concatenate(parts), dtype=dtype)

        axes = cat([p[0] for p in packs], np.int64)
        arrays = (offsets, axes, cat([p[1] for p in packs], float), cat([p[2] for p in packs], bool),
                  cat([p[3] for p in packs], np.int64), cat([p[4] for p in packs], np.int64),
                  cat([p[5] for p in packs], float), cat([c.theta for c in chains], np.int64),
                  cat([c.passive for c in chains], np.int64),
                  cat([c.ik_unknowns for c in chains], np.int64),
                  cat([nx.variable_scale(c, L) for c in chains], float), nx.twist_scale(L))
        starts = []
        for c in chains:
            x0 = np.array(c.initial, dtype=float)
            x0[c.theta] = c.preload_deflection
            starts.append(x0)
        start = cat(starts, float)
        revolute = cat([~c.var_prismatic for c in chains], bool)
        n_passive = np.array([len(c.passive) for c in chains], dtype=int)
        for a in arrays + (start, revolute, n_passive):
            a.setflags(write=False)
        slices = tuple(slice(int(offsets[i, 3]), int(offsets[i + 1, 3]))
                       for i in range(len(chains)))
        return cls(arrays, start, revolute, slices, n_passive, int(offsets[-1, 3]),
                   int(offsets[-1, 0]), any(c.posture_dependent for c in chains))
