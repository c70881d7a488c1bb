"""The compute backends and the one place that chooses between them.

Two backend modules implement the hot paths with the same functions, names and signatures
(:data:`INTERFACE`; scipy.spatial.transform's ``_rotation_xp`` / ``_rotation_cy`` are the model):

``"numba"``  :mod:`pkmstiff._backends.numba`, compiled per-posture kernels
             (:mod:`pkmstiff._backends._nb_kernels`); numba is a dependency of pkmstiff (the
             ``fast`` extra is kept as an alias); compiled once per machine, cached on disk by
             numba;
``"numpy"``  :mod:`pkmstiff._backends.numpy`, the pure-numpy batch-last path
             (:mod:`pkmstiff._backends._soa`), always available: the reference.

Choose with :func:`set_backend`, the :func:`backend` context manager or the environment variable
``PKMSTIFF_BACKEND``: ``numba`` (every call on the kernels; a call that needs a kernel that is
neither loaded nor in numba's cache prints one line and waits for its compilation), ``numpy``
(numba is never imported) or ``auto`` (the default; :func:`get_backend` then says ``"numba"``
when numba can be imported, and each call runs where it is done first, below). Library code
reads the choice through :func:`current` and never changes it; where the numba backend hands
postures back to numpy (an exactly singular matrix, an overflow) it calls
:mod:`pkmstiff._backends.numpy`'s function directly. Where the two backends' algorithms differ
(docs/architecture.md, "Backends") they agree to round-off on regular postures; each on its own
gives results that do not depend on the batch size.

The automatic choice (``auto``)
-------------------------------
Getting a kernel ready costs, once per process, ~0.5 s where numba's disk cache has it (numba's
import, LLVM's start-up, the load: :data:`_LOAD_S`) and ~10-20 s per kernel where it has not
(the compilation, :data:`_COMPILE_S`), while the numpy path costs a few milliseconds per call
plus some microseconds per posture (:data:`_NUMPY_COST`; all measured, benchmarks/README.md,
"Start-up and compilation"). Callers say how much work a call is: ``current(size)`` with
``size`` = postures x chains of the call. A call runs on the kernels when

1. its kernels are in use in this process already (loaded or compiled), or
2. its kernels are in numba's disk cache and the numpy work of this call plus the numpy work of
   the calls before it in this process (estimated, :data:`_NUMPY_COST`) reaches the load cost
   (a rent-or-buy rule: at most twice the time of the better choice made in hindsight); or
3. they are not in the cache and this call, plus the numpy work its functions did before in
   this process for want of their kernels, would take numpy at least as long as their
   compilation (rent or buy again): then it prints one line, ``pkmstiff: compiling the numba
   kernels, once, ~N s (cached for later runs)``, and waits for it.

Anything else runs on numpy without waiting: a single posture, a CLI ``analyze``, a batch below
those thresholds; small calls never look at the disk cache (that needs numba's import, 0.2 s)
before their numpy work adds up to the load cost. A loop of many small calls (an optimiser, a
notebook) thus runs on numpy until its numpy time reaches the compilation's, then compiles, with
the line above, once. ``pkmstiff compile`` (:func:`pkmstiff.compile_kernels`) compiles ahead.
A block of work announced by
:func:`workload` (a map) is decided once, as a whole, and each call inside runs on that backend:
a map is never half on one backend. The choice picks a backend and nothing else: a call's results
are that backend's, bit for bit; the two differ by round-off, so the first small calls of a fresh
process (or install) give numpy's numbers and later ones may give the kernels'. Pin a backend
(``PKMSTIFF_BACKEND``, :func:`set_backend`) for results that must not change by a bit.

Whether numba's disk cache holds a kernel is read from numba's own index file of the function
(through the dispatcher's cache locator, :func:`_in_disk_cache`): numba keys it by its version,
the source file's stamp, the function's bytecode, the signature and the CPU (name and features),
so it is exactly what a call would load; a marker file of ours could not see numba's cache being
cleared or the source being edited. Which kernels an interface function needs is read from the
numba backend's code (:func:`_kernels`), so that new kernels need no list here.
"""

from __future__ import annotations

import contextlib
import os
import sys
import threading
import time

from .._util.checks import short_repr
from ..errors import InputError, MissingDependencyError

__all__ = ["BACKENDS", "INTERFACE", "set_backend", "get_backend", "backend", "current",
           "function", "workload", "decide", "pinned", "compile_all"]

BACKENDS = ("auto", "numba", "numpy")

#: the functions every backend module implements, with the same signature in each
#: (tests/test_backends.py checks it): see :mod:`pkmstiff._backends.numpy` for their contracts
INTERFACE = ("chain_stiffness", "stiffness_chunk", "newton_equilibrium", "loaded_stiffness",
             "inverse_kinematics", "robot_inverse_kinematics", "robot_stiffness", "eigh_3x3")

_requested = None  # set_backend's choice; None: the environment variable, else "auto"
_numba_ok = None    # cached result of the import attempt

# -- the cost model of the automatic choice ------------------------------------------------------
# Measured on the machine of benchmarks/README.md ("Start-up and compilation": a 2-core AMD EPYC,
# numba 0.68.1, the 3-PUU example, medians): the numpy backend's seconds for a call of n
# chain-postures, a + b n; the compilation of each kernel (a numba dispatcher of
# pkmstiff._backends._nb_*, by name) in a fresh process with an empty cache; the cost of getting
# kernels from numba's cache (numba's import 0.2 s + the first kernel 0.3 s, LLVM's start-up; each
# further kernel 0.03 s). Only ratios matter to the choice, so another machine's speed moves the
# thresholds little; a number off by 2x costs at most 2x on the work it misjudges.
_NUMPY_COST = {
    "inverse_kinematics": (3.5e-3, 18e-6),
    "robot_inverse_kinematics": (6.5e-3, 18e-6),
    "chain_stiffness": (1.0e-3, 5e-6),
    "stiffness_chunk": (3.5e-3, 5e-6),
    "robot_stiffness": (3.5e-3, 5e-6),
    "newton_equilibrium": (3.3e-3, 65e-6),
    "loaded_stiffness": (1.5e-3, 27e-6),
    "eigh_3x3": (2e-5, 1e-6),
}
_DEFAULT_NUMPY_COST = (1e-3, 20e-6)
_COMPILE_S = {"inverse_kinematics": 10.0, "chain_stiffness": 8.5, "sum_and_invert": 1.0,
              "lockstep_stiffness": 45.0, "lockstep_op_values": 2.0,
              "newton_equilibrium": 17.0, "loaded_stiffness": 11.0,
              "robot_inverse_kinematics": 10.0, "robot_stiffness": 12.0, "robot_op_values": 1.0,
              "eigh_3x3": 4.0, "lockstep_inverse_kinematics": 20.0,
              "sweep_newton_equilibrium": 15.0, "sweep_loaded_stiffness": 12.0}
_DEFAULT_COMPILE_S = 10.0
_LOAD_S = 0.5       # the first kernels of a process, from the disk cache
_LOAD_NEXT_S = 0.05  # a further kernel

_lock = threading.RLock()
_ready = set()       # interface functions whose kernels this process uses (auto and numba)
_absent = {}         # function -> seconds to compile its kernels (neither loaded nor cached)
_announced = set()   # kernels whose compilation has been announced
_spent = 0.0         # estimated numpy seconds of the automatic choice's calls run on numpy
_spent_by = {}       # function -> the same, of that function's calls run for want of kernels
_pin = None          # the backend a workload() block decided, or None
_pin_blocks = 0      # workload() blocks open, in all threads (the last one to end clears _pin)
_kernel_index = {}   # function -> {kernel name: dispatcher} (see _kernels)
_modules = {}        # "numpy" / "numba" -> the backend module
_local = threading.local()  # .name: this thread's pinned() backend, if any


def _numba_available() -> bool:
    global _numba_ok
    if _numba_ok is None:
        try:
            from . import numba  # noqa: F401  (the kernels compile lazily, on first call)
            _numba_ok = True
        except ImportError:
            _numba_ok = False
    return _numba_ok


def _missing_numba(where="the numba backend"):
    return MissingDependencyError(f"{where} needs numba, which is not installed: "
                                  "pip install numba (or pip install 'pkmstiff[fast]')",
                                  extra="fast", package="numba")


def set_backend(name: str) -> None:
    """Select the compute backend: ``"auto"``, ``"numba"`` or ``"numpy"`` (see module docs).

    Raises InputError for an unknown name, MissingDependencyError (extra ``fast``) for ``"numba"``
    when numba is not installed."""
    global _requested
    _check(name, "set_backend")
    if name == "numba" and not _numba_available():
        raise _missing_numba()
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


def _mode() -> str:
    """The backend asked for: this thread's :func:`pinned` one, else set_backend's choice, else
    ``PKMSTIFF_BACKEND``, else ``"auto"``."""
    name = getattr(_local, "name", None)
    if name is not None:
        return name
    name = _requested
    if name is None:
        raw = _environment_value()
        if raw == _env_read[0]:
            return _env_read[1]
        name = (os.environ.get("PKMSTIFF_BACKEND") or "auto").strip().lower() or "auto"
        _check(name, "PKMSTIFF_BACKEND")
        _env_read[:] = [raw, name]
    return name


_env_read = [None, "auto"]  # the last PKMSTIFF_BACKEND value read (None: unset) and its meaning
# os.environ's own store and its key for PKMSTIFF_BACKEND (CPython's os._Environ): read at every
# call (the variable may change while the process runs), and os.environ.get costs ~1 us, a few
# per cent of a single posture's call; where the store is not there, os.environ.get
_ENV_STORE = getattr(os.environ, "_data", None)
_ENV_KEY = (os.environ.encodekey("PKMSTIFF_BACKEND")
            if _ENV_STORE is not None and hasattr(os.environ, "encodekey") else None)


def _environment_value():
    """PKMSTIFF_BACKEND as os.environ holds it (encoded; None: unset)."""
    if _ENV_KEY is None:
        return os.environ.get("PKMSTIFF_BACKEND")
    return _ENV_STORE.get(_ENV_KEY)


def get_backend() -> str:
    """The backend in use: ``"numba"`` or ``"numpy"``.

    ``"numba"`` under ``auto`` when numba can be imported (this imports it): the kernels are then
    the backend, though a small call runs on numpy while they are not ready in this process (the
    automatic choice, module docs)."""
    name = _mode()
    if name == "numpy":
        return "numpy"
    if _numba_available():
        return "numba"
    if name == "numba":
        raise _missing_numba("PKMSTIFF_BACKEND=numba: the numba backend")
    return "numpy"


def _module(name):
    module = _modules.get(name)
    if module is None:
        if name == "numba":
            from . import numba as module
        else:
            from . import numpy as module
        _modules[name] = module
    return module


def current(size=None):
    """The backend for a call of ``size`` postures x chains: ``current(size).<function>`` is that
    :data:`INTERFACE` function of the backend chosen for the call (module docs, "The automatic
    choice"). ``size=None``: unknown, taken as a small call. With a pinned backend
    (``PKMSTIFF_BACKEND``, :func:`set_backend`) and no size, the module itself."""
    mode = _mode()
    if mode == "numpy":
        return _module("numpy")
    if mode == "numba" and size is None:
        if not _numba_available():
            raise _missing_numba("PKMSTIFF_BACKEND=numba: the numba backend")
        return _module("numba")
    return _Chooser(size, mode)


def function(name, size=None):
    """The :data:`INTERFACE` function ``name`` of the backend chosen for a call of ``size``
    postures x chains: ``current(size).<name>`` without the intermediate object (the
    single-posture path, where a microsecond counts)."""
    mode = _mode()
    if mode == "numpy":
        return getattr(_module("numpy"), name)
    if name in _ready and (mode == "numba" or _pin != "numpy"):    # _choose's fast path
        return getattr(_module("numba"), name)
    return getattr(_choose(name, size, mode), name)


class _Chooser:
    """``current(size)``: each attribute is the function of that name of the backend chosen for
    a call of ``size`` postures x chains."""

    __slots__ = ("size", "mode")

    def __init__(self, size, mode):
        self.size, self.mode = size, mode

    def __getattr__(self, name):
        return getattr(_choose(name, self.size, self.mode), name)

    def __repr__(self):
        return f"<pkmstiff backend choice for {self.size} postures x chains ({self.mode})>"


def _choose(name, size, mode):
    """The backend module for one call of function ``name`` on ``size`` postures x chains."""
    if name in _ready:      # fast path: its kernels are in use in this process
        if mode == "numba" or _pin != "numpy":
            return _module("numba")
    if mode == "numba":
        with _lock:
            _prepare((name,))
        return _module("numba")
    if _pin == "numpy" or _numba_ok is False:
        return _module("numpy")
    with _lock:
        if _pin == "numba":
            _prepare((name,))
            return _module("numba")
        return _module(_decide((name,), size))


def _decide(names, size) -> str:
    """``"numba"`` or ``"numpy"`` for work of ``size`` postures x chains by each of the functions
    ``names`` under the automatic choice (module docs); call with the lock held."""
    estimate = sum(_numpy_seconds(n, size) for n in names)
    if "pkmstiff._backends.numba" in sys.modules and _numba_ok \
            and not any(_missing(n, disk=False) for n in names):
        _ready.update(names)                      # loaded in this process already
        return "numba"
    if any(n in _absent for n in names):          # known: not in the cache
        compile_s = sum(_absent.get(n, 0.0) for n in names)
        if estimate + _waited(names) >= compile_s:
            return _use(names)
        return _on_numpy(names, size)
    if _spent + estimate < (_LOAD_NEXT_S if _ready else _LOAD_S):
        return _on_numpy(names, size)             # not worth numba's import and a load
    if not _numba_available():
        return "numpy"
    missing = _missing_all(names)
    if not missing:                               # in numba's disk cache
        _ready.update(names)
        return "numba"
    compile_s = _compile_estimate(names, missing)
    if estimate + _waited(names) >= compile_s:
        return _use(names)
    for n in names:
        if _missing(n):
            _absent[n] = _compile_estimate((n,), _missing(n))
    return _on_numpy(names, size)


def _use(names) -> str:
    _prepare(names)
    return "numba"


def _on_numpy(names, size) -> str:
    """Run a call of the functions ``names`` on numpy for want of compiled kernels, counting its
    estimated numpy time (:func:`_waited`)."""
    global _spent
    for n in names:
        seconds = _numpy_seconds(n, size)
        _spent += seconds
        _spent_by[n] = _spent_by.get(n, 0.0) + seconds
    return "numpy"


def _waited(names) -> float:
    """Estimated numpy seconds the functions ``names`` have run in this process for want of
    their compiled kernels: once that and the call at hand reach the compilation's cost, the
    kernels are compiled (rent or buy: the total is at most twice the better choice's)."""
    return sum(_spent_by.get(n, 0.0) for n in names)


def _prepare(names) -> None:
    """Make the functions ``names`` run on the kernels from now on; announce a compilation."""
    if not _numba_available():
        raise _missing_numba()
    missing = _missing_all(names)
    if missing:
        _announce(missing, _compile_estimate(names, missing))
    _ready.update(names)
    for n in names:
        _absent.pop(n, None)


def _announce(missing, seconds) -> None:
    """One line on stderr before kernels are compiled (each kernel announced once a process)."""
    if any(k not in _announced for k in missing):
        from .._util.progress import status

        status(f"compiling the numba kernels, once, ~{seconds:.0f} s (cached for later runs)")
        _announced.update(missing)


def _numpy_seconds(name, size) -> float:
    a, b = _NUMPY_COST.get(name, _DEFAULT_NUMPY_COST)
    return a + b * (1 if size is None else max(float(size), 0.0))


def _compile_seconds(kernels) -> float:
    return sum(_COMPILE_S.get(k, _DEFAULT_COMPILE_S) for k in kernels)


def _compile_estimate(names, missing) -> float:
    """Seconds to compile the ``missing`` kernels of the functions ``names``: those the functions
    call themselves (a kernel reached only through another function of the backend module, e.g. a
    fallback path, may never be called), or all where none of those is missing."""
    direct = set()
    for n in names:
        direct.update(_kernels(n, direct=True))
    own = [k for k in missing if k in direct]
    return _compile_seconds(own or missing)


def _missing_all(names) -> dict:
    missing = {}
    for n in names:
        missing.update(_missing(n))
    return missing


def _missing(name, disk=True) -> dict:
    """The kernels of function ``name`` that are not loaded in this process (and, with ``disk``,
    not in numba's disk cache either): {kernel name: dispatcher}."""
    return {k: d for k, d in _kernels(name).items()
            if not d.overloads and not (disk and _in_disk_cache(d))}


def _kernels(name, direct=False) -> dict:
    """The compiled kernels (numba dispatchers of the ``pkmstiff._backends._nb_*`` modules) that
    the numba backend's function ``name`` calls, directly or through the backend module's other
    functions: read from their code (the names they use), so that a new kernel needs no entry
    here. A name both a kernel and something else counts as the kernel (the check is then only
    stricter). ``direct``: only those named in the function itself."""
    found = _kernel_index.get((name, direct))
    if found is None:
        import types

        from numba.core.dispatcher import Dispatcher

        nbm = _module("numba")
        kernels = {}
        for mod in list(vars(nbm).values()):
            if isinstance(mod, types.ModuleType) and mod.__name__.startswith(__name__ + "._nb"):
                for attr, obj in vars(mod).items():
                    if isinstance(obj, Dispatcher):
                        kernels.setdefault(attr, obj)
        found, seen = {}, set()

        def walk(code):
            if code in seen:
                return
            seen.add(code)
            for n in code.co_names:
                if n in kernels:
                    found[n] = kernels[n]
                fn = vars(nbm).get(n)
                if (not direct and isinstance(fn, types.FunctionType)
                        and fn.__module__ == nbm.__name__):
                    walk(fn.__code__)
            for const in code.co_consts:
                if isinstance(const, types.CodeType):
                    walk(const)

        fn = getattr(nbm, name, None)
        if isinstance(fn, types.FunctionType):
            walk(fn.__code__)
        _kernel_index[(name, direct)] = found
    return found


def _in_disk_cache(dispatcher) -> bool:
    """Whether numba's disk cache has an entry of ``dispatcher`` that this process can load: its
    index file (found by numba's own cache locator) is of this numba version and of the current
    source stamp (numba's ``_load_index`` checks both), and holds a key made as numba makes it
    for this CPU and this bytecode, whose data file exists. False where anything about numba's
    internals is not as expected (then the kernel counts as not compiled: at worst a compilation
    is announced that turns out to be a load)."""
    try:
        cache = dispatcher._cache
        index = cache._cache_file._load_index()
        if not index:
            return False
        codegen = dispatcher.targetctx.codegen()
        for key, data_name in index.items():
            if key == cache._index_key(key[0], codegen) and \
                    os.path.exists(os.path.join(cache._cache_path, data_name)):
                return True
    except Exception:  # noqa: BLE001 - numba's private API changed: assume not cached
        return False
    return False


def decide(size, functions) -> str:
    """The backend for a block of work of ``size`` postures x chains by each of the interface
    ``functions``, decided as :func:`workload` decides it, without pinning it: ``"numba"`` or
    ``"numpy"``. For work that runs elsewhere under :func:`pinned` (a sweep's tasks, in this
    process or on Dask's workers), so that every task runs on the one backend decided here."""
    names = tuple(functions)
    mode = _mode()
    if mode == "numpy":
        return "numpy"
    if mode == "numba":
        with _lock:
            _prepare(names)
        return "numba"
    if _pin is not None:
        return _pin
    if _numba_ok is False:
        return "numpy"
    with _lock:
        return _decide(names, size)


@contextlib.contextmanager
def workload(size, functions):
    """Decide the backend once for a block of work (a map): ``size`` postures x chains for each
    of the interface ``functions`` it calls, compared as a whole with what getting their
    kernels ready costs (module docs); every call inside the block, whatever its own size, then
    runs on that backend (a kernel the block needs and did not name is still announced before it
    compiles). Yields ``"numba"`` or ``"numpy"``. Nested blocks keep the outer decision; the
    decision holds for every thread while the block runs, and ends with the last block open in
    any thread (blocks of several threads -- a sweep's maps -- may end in any order)."""
    global _pin, _pin_blocks
    with _lock:
        choice = decide(size, functions)   # the open blocks' decision, where there are some
        if _pin_blocks == 0:
            _pin = choice
        _pin_blocks += 1
    try:
        yield choice
    finally:
        with _lock:
            _pin_blocks -= 1
            if _pin_blocks == 0:
                _pin = None


@contextlib.contextmanager
def pinned(name):
    """Run this thread's calls on backend ``name`` (``"numba"`` or ``"numpy"``, as
    :func:`decide` returns it) whatever the process-wide choice: one task of a sweep, on any
    thread or worker process. Other threads are not affected."""
    if name not in ("numba", "numpy"):
        raise InputError(f"pinned: backend must be 'numba' or 'numpy', got {short_repr(name)}")
    previous = getattr(_local, "name", None)
    _local.name = name
    try:
        yield
    finally:
        _local.name = previous


def compile_all(warm_up) -> dict:
    """Compile, or load from numba's disk cache, every kernel of the :data:`INTERFACE` functions
    by calling ``warm_up()`` (which runs them on the numba backend); announces a compilation as
    the automatic choice does. Returns ``{"seconds": wall time, "compiled": kernels that were not
    in the cache, "not_reached": kernels warm_up did not call, "cache": numba's cache folder}``
    (the wall time includes numba's import where this imports it);
    afterwards every call of this process may use the kernels."""
    start = time.perf_counter()
    if not _numba_available():
        raise _missing_numba("compiling the kernels")
    with _lock:
        missing = _missing_all(INTERFACE)
        _announce(missing, _compile_seconds(missing))
        warm_up()
        seconds = time.perf_counter() - start
        _ready.update(INTERFACE)
        _absent.clear()
        kernels = {}
        for n in INTERFACE:
            kernels.update(_kernels(n))
        not_reached = sorted(k for k, d in kernels.items() if not d.overloads)
        folder = next((getattr(getattr(d, "_cache", None), "_cache_path", None)
                       for d in kernels.values()), None)
    return {"seconds": seconds, "compiled": sorted(missing), "not_reached": not_reached,
            "cache": folder}


def _check(name, where):
    if name not in BACKENDS:
        raise InputError(f"{where}: unknown backend {short_repr(name)}; choose from "
                         f"{', '.join(BACKENDS)}", argument=where)
