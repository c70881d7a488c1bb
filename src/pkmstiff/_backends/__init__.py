"""The compute backends and the one place that chooses between them.

Two backend modules implement the hot paths with the same functions, names and signatures
(:data:`INTERFACE`; scipy.spatial.transform's ``_rotation_xp`` / ``_rotation_cy`` are the model):

``"numba"``  :mod:`pkmstiff._backends.numba`, compiled per-posture kernels
             (:mod:`pkmstiff._backends._nb_kernels`), used when numba is installed
             (``pip install 'pkmstiff[fast]'``); compiled once per machine and cached on disk;
``"numpy"``  :mod:`pkmstiff._backends.numpy`, the pure-numpy batch-last path
             (:mod:`pkmstiff._backends._soa`), always available: the reference.

``"auto"`` (default) takes numba when it can be imported. Choose with :func:`set_backend`, the
:func:`backend` context manager or the environment variable ``PKMSTIFF_BACKEND`` (``auto``,
``numba`` or ``numpy``). Library code reads the choice through :func:`current` and never changes
it; where the numba backend hands postures back to numpy (an exactly singular matrix, an overflow)
it calls :mod:`pkmstiff._backends.numpy`'s function directly. Where the two backends' algorithms
differ (docs/architecture.md, "Compute backends") they agree to round-off on regular postures;
each on its own gives results that do not depend on the batch size.
"""

from __future__ import annotations

import contextlib
import os

from .._util.checks import short_repr
from ..errors import InputError, MissingDependencyError

__all__ = ["BACKENDS", "INTERFACE", "set_backend", "get_backend", "backend", "current"]

BACKENDS = ("auto", "numba", "numpy")

#: the functions every backend module implements, with the same signature in each
#: (tests/test_backends.py checks it): see :mod:`pkmstiff._backends.numpy` for their contracts
INTERFACE = ("chain_stiffness", "stiffness_chunk", "newton_equilibrium", "loaded_stiffness",
             "inverse_kinematics")

_requested = None  # set_backend's choice; None: the environment variable, else "auto"
_numba_ok = None    # cached result of the import attempt


def _numba_available() -> bool:
    global _numba_ok
    if _numba_ok is None:
        try:
            from . import numba  # noqa: F401  (the kernels compile lazily, on first call)
            _numba_ok = True
        except ImportError:
            _numba_ok = False
    return _numba_ok


def set_backend(name: str) -> None:
    """Select the compute backend: ``"auto"``, ``"numba"`` or ``"numpy"`` (see module docs).

    Raises InputError for an unknown name, MissingDependencyError (extra ``fast``) for ``"numba"``
    when numba is not installed."""
    global _requested
    _check(name, "set_backend")
    if name == "numba" and not _numba_available():
        raise MissingDependencyError("the numba backend needs numba, which is not installed: "
                                     "pip install 'pkmstiff[fast]' (or pip install numba)",
                                     extra="fast", package="numba")
    _requested = name


@contextlib.contextmanager
def backend(name: str):
    """Context manager: use backend ``name`` inside the block, then restore the previous choice."""
    global _requested
    previous = _requested
    set_backend(name)
    try:
        yield
    finally:
        _requested = previous


def get_backend() -> str:
    """The backend in use: ``"numba"`` or ``"numpy"``."""
    name = _requested
    if name is None:
        name = os.environ.get("PKMSTIFF_BACKEND", "auto").strip().lower() or "auto"
        _check(name, "PKMSTIFF_BACKEND")
    if name == "numpy":
        return "numpy"
    if _numba_available():
        return "numba"
    if name == "numba":
        raise MissingDependencyError("PKMSTIFF_BACKEND=numba but numba is not installed: "
                                     "pip install 'pkmstiff[fast]' (or pip install numba)",
                                     extra="fast", package="numba")
    return "numpy"


def current():
    """The module of the backend in use (:func:`get_backend`): it has every :data:`INTERFACE`
    function."""
    if get_backend() == "numba":
        from . import numba as module
    else:
        from . import numpy as module
    return module


def _check(name, where):
    if name not in BACKENDS:
        raise InputError(f"{where}: unknown backend {short_repr(name)}; choose from "
                         f"{', '.join(BACKENDS)}", argument=where)
