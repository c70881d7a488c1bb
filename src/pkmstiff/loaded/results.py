"""The loaded mode's results: one chain's equilibrium (:class:`ChainEquilibrium`), a point of the
force-deflection curve (:class:`LoadStep`) and the batch's :class:`LoadedResult`."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .._numerics import SINGULAR_TOL, twist_scale as _twist_scale
from ..errors import SingularStiffnessError


@dataclass(frozen=True, eq=False)
class ChainEquilibrium:
    """One chain at its loaded equilibrium, batched (N postures).

    variables : (N, n_vars) all chain variables (actuated locked, passive q, springs theta).
    wrench : (N, 6) wrench applied to the chain at the tool point (world frame).
    stiffness : (N, 6, 6) the chain's loaded stiffness K_i^F.
    iterations : (N,) iterations of the last equilibrium solve.
    residual : (N,) final scaled residual (max of pose error in length units and static residual
        in force units).
    """

    chain: object
    variables: np.ndarray
    wrench: np.ndarray
    stiffness: np.ndarray
    iterations: np.ndarray
    residual: np.ndarray

    @property
    def name(self) -> str:
        return self.chain.name

    @property
    def passive(self) -> np.ndarray:
        """(N, n_passive) passive joint coordinates at the equilibrium."""
        return self.variables[:, self.chain.passive]

    @property
    def springs(self) -> np.ndarray:
        """(N, m) virtual spring deflections theta (chain order: actuator springs and 6-dof springs)."""
        return self.variables[:, self.chain.theta]


@dataclass(frozen=True)
class LoadStep:
    """A point of the force-deflection curve: load factor, total wrench (..., 6), displacement (..., 6),
    and whether the equilibrium there is stable."""

    load_factor: float
    wrench: np.ndarray
    displacement: np.ndarray
    stable: np.ndarray


@dataclass(frozen=True, eq=False)
class LoadedResult:
    """Loaded equilibrium and loaded stiffness for a batch of postures.

    Arrays have the posture's batch shape in front.

    Attributes
    ----------
    displacement : (..., 6) platform displacement (dp, phi) from the unloaded pose, phi a rotation
        vector applied in the world frame: R = exp([phi]x) R0.
    wrench : (..., 6) total external wrench on the platform, the sum of the chain wrenches.
    stiffness : (..., 6, 6) loaded stiffness K^F (not symmetric in general under moments).
    stable : (...,) bool: K^F positive definite (its symmetric part, scaled) and every chain
        internally stable (its energy Hessian with the tool frame held is positive definite);
        together these make the equilibrium stable under the applied (dead) load.
    min_eigenvalue : (...,) smallest eigenvalue of the symmetric part of the scaled K^F (force/length).
    weakest_direction : (..., 6) its unit twist direction.
    method : str
    chains : tuple of ChainEquilibrium (flat batch axis)
    iterations : (...,) largest number of iterations over the chains (last solve)
    residual : (...,) largest final residual over the chains
    curve : list of LoadStep (prescribed wrench) or None (prescribed displacement)
    discretisation : LinkDiscretisation or None: the segments chosen for ``segments: auto`` links
    gravity : (3,) the gravity acceleration the weights were taken with, or None (no gravity);
        with gravity, ``wrench`` is the external wrench besides the weights (the payload's too)
    """

    displacement: np.ndarray
    wrench: np.ndarray
    stiffness: np.ndarray
    stable: np.ndarray
    min_eigenvalue: np.ndarray
    weakest_direction: np.ndarray
    method: str
    chains: tuple
    iterations: np.ndarray
    residual: np.ndarray
    curve: list | None
    batch_shape: tuple
    length_scale: float
    serial_compliance: np.ndarray | None = None
    #: for a robot with ``segments: auto`` links, how they were discretised
    #: (:class:`pkmstiff.loaded.segments.LinkDiscretisation`); None otherwise
    discretisation: object = None
    gravity: np.ndarray | None = None

    @property
    def compliance(self) -> np.ndarray:
        """(K^F)^-1 (..., 6, 6); SingularStiffnessError where K^F is singular.

        For a serial robot (one chain without passive joints) it is computed directly as
        J_theta (K_theta - H_theta_theta)^-1 J_theta^T, which keeps full accuracy even when some
        springs are many orders of magnitude stiffer than others."""
        if self.serial_compliance is not None:
            return self.serial_compliance
        D = _twist_scale(self.length_scale)
        Ks = self.stiffness.reshape(-1, 6, 6) / np.outer(D, D)
        sv = np.linalg.svd(Ks, compute_uv=False)
        bad = sv[:, -1] <= SINGULAR_TOL * sv[:, 0]
        if bad.any():
            raise SingularStiffnessError(
                f"the loaded stiffness matrix is singular at {int(bad.sum())} posture(s) (first: flat "
                f"index {int(np.nonzero(bad)[0][0])}); the equilibrium is at a stability limit",
                indices=np.nonzero(bad)[0])
        Cs = np.linalg.solve(Ks, np.broadcast_to(np.eye(6), Ks.shape))
        return (Cs / np.outer(D, D)).reshape(self.stiffness.shape)

    def to_dict(self) -> dict:
        """The result as the JSON-ready ``"loaded"`` object of ``pkmstiff analyze --json``
        (docs/json-output.md): the same keys and numbers, lists and Python numbers only; the
        compliance is None where K^F is singular. The whole document of the loaded mode (the
        unloaded keys and ``"loaded"``) is ``robot.stiffness(posture).to_dict(loaded=self)``.

        Returns
        -------
        dict
            For a single posture the object; for a batch ``{"batch_shape": [...], "postures":
            [object, ...]}``, one per posture in flat (C) order.
        """
        from .._util.resultjson import loaded_to_dict

        return loaded_to_dict(self)

    def save(self, path):
        """Write :meth:`to_dict` to ``path`` as JSON (UTF-8, strict: no NaN, indented as
        ``analyze --json``); returns the path (:class:`pathlib.Path`).

        Raises
        ------
        PkmstiffError
            The file cannot be written.
        """
        from .._util.resultjson import save_document

        return save_document(self.to_dict(), path)


def _fmt6(w) -> str:
    return "(" + ", ".join(f"{float(v):.4g}" for v in np.ravel(w)) + ")"

