"""The lockstep kernel of the unloaded stiffness (pkmstiff._backends._nb_lockstep: tiles of
postures, vectorised across postures) against the per-posture kernels it replaces for robots with
constant springs (pkmstiff._backends._nb_kernels.chain_stiffness + sum_and_invert): the same
steps in the same order per posture, so the same bits, for every batch size (partial tiles and
blocks included) and for the postures handed to the robust path."""

from pathlib import Path

import numpy as np
import pytest

import pkmstiff
from pkmstiff import _backends

pytestmark = pytest.mark.skipif(not _backends._numba_available(), reason="numba not installed")
EXAMPLES = Path(__file__).resolve().parents[1] / "examples"


def chunk(robot, posture, lockstep, monkeypatch):
    from pkmstiff._backends import numba as nbb

    if not lockstep:
        monkeypatch.setattr(nbb, "_lockstep_arrays", lambda chains, L: None)
    N, n = len(posture.position), len(robot.chains)
    K_chain, K, C = np.empty((n, N, 6, 6)), np.empty((N, 6, 6)), np.empty((N, 6, 6))
    slow = nbb.stiffness_chunk(robot.chains, list(posture.variables), robot.length_scale,
                               K_chain, 0, K, C)
    monkeypatch.undo()
    return K_chain, K, C, np.asarray(slow, dtype=bool)


@pytest.mark.parametrize("name", ["orthoglide_3puu.yaml", "gough_stewart_6ups.yaml",
                                  "serial_arm.yaml"])
@pytest.mark.parametrize("n", [1, 127, 129, 700])
def test_lockstep_equals_the_per_posture_kernels_bit_for_bit(name, n, monkeypatch):
    from pkmstiff._backends import numba as nbb

    robot = pkmstiff.load(EXAMPLES / name)
    assert nbb._lockstep_arrays(robot.chains, robot.length_scale) is not None  # it applies
    chain = robot.chains[0]
    x = np.array(chain.initial, dtype=float)
    x[chain.theta] = 0.0
    from pkmstiff.kinematics import forward

    home = forward(chain, x[None]).position[0]
    rng = np.random.default_rng(n)
    points = home + 0.05 * robot.length_scale * rng.uniform(-1, 1, (n, 3))
    with pkmstiff.backend("numba"):
        posture = robot.posture(points, on_unreachable="mark")
    keep = np.flatnonzero(posture.reachable)
    assert len(keep) >= max(1, n // 2)
    posture = posture.select(keep)
    a = chunk(robot, posture, True, monkeypatch)
    b = chunk(robot, posture, False, monkeypatch)
    for u, v in zip(a, b):
        assert u.shape == v.shape and u.tobytes() == v.tobytes()


def test_a_singular_posture_is_handed_over_alike(monkeypatch):
    """The hexapod's platform in its base plane (rank 3): both kernels flag it for the robust
    path, with the regular posture beside it computed alike."""
    robot = pkmstiff.load(EXAMPLES / "gough_stewart_6ups.yaml")
    with pkmstiff.backend("numba"):
        posture = robot.posture([[0.0, 0.0, 700.0], [0.0, 0.0, 0.0]])
    a = chunk(robot, posture, True, monkeypatch)
    b = chunk(robot, posture, False, monkeypatch)
    assert a[3].tolist() == b[3].tolist() == [False, True]
    assert a[1][0].tobytes() == b[1][0].tobytes()

