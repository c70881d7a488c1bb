"""Fixtures shared by several test modules: the shipped Orthoglide examples."""

from pathlib import Path

import pytest

import pkmstiff

EXAMPLES = Path(__file__).resolve().parents[1] / "examples"


@pytest.fixture(scope="session")
def puu():
    """The 3-PUU Orthoglide example."""
    return pkmstiff.load(EXAMPLES / "orthoglide_3puu.yaml")


@pytest.fixture(scope="session")
def prpar():
    """The 3-PRPaR Orthoglide example."""
    return pkmstiff.load(EXAMPLES / "orthoglide_3prpar.yaml")


def _available_backends():
    from pkmstiff import _backends

    return ["numba", "numpy"] if _backends._numba_available() else ["numpy"]


@pytest.fixture(params=_available_backends())
def every_backend(request):
    """Run a test on each compute backend (numba kernels and the pure-numpy path). Test modules
    that import it under an autouse fixture run all their tests on both."""
    from pkmstiff import _backends

    with _backends.backend(request.param):
        yield request.param
