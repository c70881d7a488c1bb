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
