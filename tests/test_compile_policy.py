"""The automatic backend choice (pkmstiff._backends, "The automatic choice"): small work never
waits for numba's compilation and runs on numpy while the kernels are not ready, big work announces
the compilation in one line, a map is decided once as a whole, a pinned backend is obeyed, and a
call's results are exactly those of the backend chosen. Plus the light imports (``import pkmstiff``
and ``pkmstiff --help`` import neither numba nor matplotlib nor scipy.optimize) and the
``compile`` command. No timing here: the times are in benchmarks/README.md."""

import json
import math
import os
import subprocess
import sys
import tomllib
from pathlib import Path

import numpy as np
import pytest

import pkmstiff
from pkmstiff import _backends
from pkmstiff._backends import numpy as numpy_backend

ROOT = Path(__file__).resolve().parents[1]
EXAMPLE = ROOT / "examples" / "orthoglide_3puu.yaml"
needs_numba = pytest.mark.skipif(not _backends._numba_available(), reason="numba not installed")
_real_kernels = _backends._kernels
COMPILING = "pkmstiff: compiling the numba kernels, once, ~"


def run_python(code, env=None, timeout=600):
    """``python -c code`` in a fresh process (PYTHONPATH: this checkout's src); its stdout."""
    full = dict(os.environ)
    full["PYTHONPATH"] = str(ROOT / "src") + os.pathsep + full.get("PYTHONPATH", "")
    full.pop("PKMSTIFF_BACKEND", None)
    full.update(env or {})
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=full,
                          timeout=timeout, cwd=ROOT)
    assert done.returncode == 0, done.stderr
    return done.stdout, done.stderr


# -- light imports ---------------------------------------------------------------------------------
HEAVY = ("numba", "matplotlib", "scipy.optimize", "scipy.spatial")
# scipy.spatial: scipy's Rotation costs ~0.4 s to import; transforms.py imports it on first use


def test_import_pkmstiff_imports_no_heavy_module():
    out, _ = run_python("import sys, pkmstiff; print(sorted(sys.modules))")
    modules = set(eval(out))
    assert not [m for m in HEAVY if m in modules]


def test_help_imports_no_heavy_module():
    out, _ = run_python("import sys\nfrom pkmstiff.cli import main\n"
                        "try:\n    main(['--help'])\nexcept SystemExit:\n    pass\n"
                        "print(repr(sorted(sys.modules)))")
    modules = set(eval(out.splitlines()[-1]))
    assert not [m for m in HEAVY if m in modules]
    assert "compile" in out


def test_rotation_arrays_without_a_turn_import_no_scipy_spatial():
    """A batch given rotation vectors (the general path's check for a scipy Rotation) and a
    single pose: neither needs scipy.spatial while no Rotation exists (maps pass their rotation
    as an array: the import would cost them ~0.2 s)."""
    code = ("import sys, numpy as np, pkmstiff\n"
            f"robot = pkmstiff.load({str(EXAMPLE)!r})\n"
            "with pkmstiff.backend('numpy'):\n"
            "    robot.posture(np.zeros((100, 3)), np.zeros(3))\n"
            "    robot.posture([0.0, 0.0, 0.0], [0.0, 0.0, 0.0])\n"
            "print('scipy.spatial' in sys.modules)")
    out, _ = run_python(code)
    assert out.split() == ["False"]


def test_numba_is_a_core_dependency_and_fast_still_installs():
    project = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]
    assert any(d.startswith("numba") for d in project["dependencies"])
    assert "fast" in project["optional-dependencies"]      # pip install '.[fast]' keeps working


# -- the CLI's first command on an empty numba cache -------------------------------------------
@needs_numba
def test_analyze_on_an_empty_cache_neither_waits_nor_imports_numba(tmp_path):
    """The README's first command with no compiled kernel anywhere (an empty NUMBA_CACHE_DIR):
    numpy computes it (numba is not even imported, nothing on stderr) and its output is the
    numpy backend's, character for character."""
    code = ("import sys, io\nfrom pkmstiff.cli import main\nout = io.StringIO()\n"
            f"rc = main(['analyze', {str(EXAMPLE)!r}, '--at', '0', '0', '0', '--json'], out=out)\n"
            "print(rc, 'numba' in sys.modules)\nprint(out.getvalue())")
    env = {"NUMBA_CACHE_DIR": str(tmp_path / "cache")}
    auto, err = run_python(code, env)
    assert err == ""
    assert auto.splitlines()[0] == "0 False"
    numpy_out, _ = run_python(code, dict(env, PKMSTIFF_BACKEND="numpy"))
    assert auto == numpy_out
    assert not list(tmp_path.rglob("*.nbi"))               # nothing compiled


# -- the decision, on fake kernel states ---------------------------------------------------------
class _FakeKernel:
    def __init__(self, key, state):
        self.key, self._state = key, state

    @property
    def overloads(self):
        return {"sig": None} if self._state.get(self.key) == "loaded" else {}


@pytest.fixture
def policy(monkeypatch):
    """A fresh automatic choice whose kernels are fakes: ``state["k_<function>"]`` is "absent"
    (default), "cached" (in numba's disk cache) or "loaded" (in this process). The functions the
    choice returns are the real ones of the chosen backend."""
    if not _backends._numba_available():
        pytest.skip("numba not installed")
    state, fakes = {}, {}

    def kernels(name, direct=False):
        key = f"k_{name}"
        return {key: fakes.setdefault(key, _FakeKernel(key, state))}

    monkeypatch.setattr(_backends, "_kernels", kernels)
    monkeypatch.setattr(_backends, "_in_disk_cache", lambda d: state.get(d.key) == "cached")
    for attr, value in [("_ready", set()), ("_absent", {}), ("_announced", set()),
                        ("_spent", 0.0), ("_spent_by", {}), ("_pin", None), ("_pin_blocks", 0),
                        ("_requested", None), ("_COMPILE_S", {})]:
        monkeypatch.setattr(_backends, attr, value)
    monkeypatch.delenv("PKMSTIFF_BACKEND", raising=False)
    return state


def numba_backend():
    from pkmstiff._backends import numba

    return numba


def ik(size):
    return _backends.current(size).inverse_kinematics


def threshold(name):
    """The smallest call (postures x chains) whose numpy estimate reaches the default compile
    estimate of one kernel: the rule of the automatic choice for kernels not in the cache."""
    a, b = _backends._NUMPY_COST[name]
    return math.ceil((_backends._DEFAULT_COMPILE_S - a) / b)


def test_small_calls_run_on_numpy_without_a_word(policy, capsys):
    assert ik(None) is numpy_backend.inverse_kinematics
    assert ik(1) is numpy_backend.inverse_kinematics
    assert ik(threshold("inverse_kinematics") // 2) is numpy_backend.inverse_kinematics
    assert _backends.get_backend() == "numba"      # its meaning is kept: numba is the backend
    assert capsys.readouterr().err == ""


def test_big_call_announces_the_compilation_once_then_uses_the_kernels(policy, capsys):
    n = threshold("inverse_kinematics")
    assert ik(n - 1) is numpy_backend.inverse_kinematics   # the rule's edge
    capsys.readouterr()
    assert ik(n) is numba_backend().inverse_kinematics
    err = capsys.readouterr().err.splitlines()
    assert err == [f"{COMPILING}10 s (cached for later runs)"]
    assert ik(n) is numba_backend().inverse_kinematics
    assert ik(1) is numba_backend().inverse_kinematics     # ready now: small calls too
    assert capsys.readouterr().err == ""


def test_cached_kernels_are_loaded_once_numpy_work_reaches_the_load_cost(policy, capsys):
    """Rent or buy: single calls stay on numpy until their estimated numpy time reaches the cost
    of loading the kernels from the cache, then every call uses the kernels (no message: nothing
    compiles)."""
    policy["k_inverse_kinematics"] = "cached"
    a = _backends._NUMPY_COST["inverse_kinematics"][0] + _backends._NUMPY_COST[
        "inverse_kinematics"][1]
    expected, spent = 0, 0.0
    while spent + a < _backends._LOAD_S:                   # the rule, replayed
        spent += a
        expected += 1
    chosen = [ik(1) is numba_backend().inverse_kinematics for _ in range(expected + 3)]
    assert chosen == [False] * expected + [True] * 3
    assert capsys.readouterr().err == ""


def test_kernels_loaded_in_this_process_are_used_at_once(policy):
    policy["k_stiffness_chunk"] = "loaded"
    assert _backends.current(1).stiffness_chunk is numba_backend().stiffness_chunk


def test_many_small_calls_on_numpy_end_in_one_announced_compilation(policy, capsys):
    """Rent or buy for the compilation: small calls run on numpy, silently, until their summed
    numpy estimate reaches the compile estimate; that call announces the compilation (one line)
    and uses the kernels, and so do the calls after it."""
    a = sum(_backends._NUMPY_COST["inverse_kinematics"])      # one call of one posture
    before = math.ceil(_backends._DEFAULT_COMPILE_S / a) - 1    # the rule, replayed: the calls
    while (before + 1) * a < _backends._DEFAULT_COMPILE_S:      # whose sum stays below it
        before += 1
    while before * a >= _backends._DEFAULT_COMPILE_S:
        before -= 1
    assert all(ik(1) is numpy_backend.inverse_kinematics for _ in range(before))
    assert capsys.readouterr().err == ""
    assert ik(1) is numba_backend().inverse_kinematics
    assert capsys.readouterr().err.splitlines() == [f"{COMPILING}10 s (cached for later runs)"]
    assert ik(1) is numba_backend().inverse_kinematics
    assert capsys.readouterr().err == ""


def test_a_pinned_backend_is_obeyed(policy, monkeypatch, capsys):
    with _backends.backend("numba"):                       # compile and wait, with the message
        assert ik(1) is numba_backend().inverse_kinematics
        assert capsys.readouterr().err.startswith(COMPILING)
        assert _backends.current() is numba_backend()

    def no_look(*args, **kwargs):
        raise AssertionError("PKMSTIFF_BACKEND=numpy must not look at the kernels")

    monkeypatch.setattr(_backends, "_kernels", no_look)
    monkeypatch.setenv("PKMSTIFF_BACKEND", "numpy")
    assert _backends.current(10**9) is numpy_backend
    with _backends.workload(10**9, ("inverse_kinematics",)) as choice:
        assert choice == "numpy" and _backends.current(10**9) is numpy_backend


def test_results_are_the_chosen_backends_bit_for_bit(policy, puu):
    points = np.random.default_rng(1).uniform(-40, 40, (20, 3))

    def both():
        p = puu.posture(points)
        return p, puu.stiffness(p)

    p, s = both()                                          # small: numpy
    with _backends.backend("numpy"):
        p0, s0 = both()
    assert all(np.array_equal(a, b) for a, b in zip(p.variables, p0.variables))
    assert np.array_equal(s.stiffness, s0.stiffness) and np.array_equal(s.compliance, s0.compliance)
    for name in _backends.INTERFACE:                      # now every kernel is "loaded"
        policy[f"k_{name}"] = "loaded"
    p, s = both()
    with _backends.backend("numba"):
        p1, s1 = both()
    assert all(np.array_equal(a, b) for a, b in zip(p.variables, p1.variables))
    assert np.array_equal(s.stiffness, s1.stiffness) and np.array_equal(s.compliance, s1.compliance)


@pytest.mark.parametrize("cheap", [False, True])
def test_a_map_is_decided_once_as_a_whole(policy, puu, monkeypatch, cheap):
    """A map of small chunks: every call inside runs on the backend its total work was given
    (numpy with the real compile estimates; the kernels where compiling is made cheap), and the
    map is that backend's map bit for bit."""
    from pkmstiff.maps import stiffness_map

    if cheap:  # compiling and loading made cheap: the map's numpy work outweighs both
        monkeypatch.setattr(_backends, "_COMPILE_S",
                            {f"k_{n}": 1e-4 for n in _backends.INTERFACE})
        monkeypatch.setattr(_backends, "_LOAD_S", 1e-4)
        monkeypatch.setattr(_backends, "_LOAD_NEXT_S", 1e-4)
    chosen = []
    real_choose = _backends._choose

    def spy(name, size, mode):
        module = real_choose(name, size, mode)
        chosen.append(module.__name__.rsplit(".", 1)[1])
        return module

    monkeypatch.setattr(_backends, "_choose", spy)
    g = np.linspace(-40.0, 40.0, 4)
    points = np.stack(np.meshgrid(g, g, g, indexing="ij"), axis=-1)
    m = stiffness_map(puu, points, chunk=8, workers=1)
    expected = "numba" if cheap else "numpy"
    assert chosen and set(chosen) == {expected}
    monkeypatch.setattr(_backends, "_choose", real_choose)
    with _backends.backend(expected):
        ref = stiffness_map(puu, points, chunk=8, workers=1)
    for k in m.matrices:
        assert np.array_equal(m.matrices[k], ref.matrices[k], equal_nan=True)


# -- the real kernels and numba's cache --------------------------------------------------------
@needs_numba
def test_each_interface_function_names_its_kernels():
    found = {n: set(_real_kernels(n)) for n in _backends.INTERFACE}
    assert all(found.values()), found
    assert {"inverse_kinematics"} <= found["inverse_kinematics"]
    assert {"chain_stiffness", "sum_and_invert"} <= found["stiffness_chunk"]
    assert {"newton_equilibrium"} <= found["newton_equilibrium"]
    assert {"loaded_stiffness"} <= found["loaded_stiffness"]


@needs_numba
def test_the_disk_cache_check_sees_what_numba_will_load(tmp_path):
    """On an empty cache folder the kernel is not cached; once a process compiled it, a new
    process sees it cached before calling it, and then loads it without compiling."""
    code = ("import sys, numpy as np\nfrom pkmstiff import _backends\n"
            "from pkmstiff._backends import _nb_kernels as nb\n"
            "d = nb.sum_and_invert\nprint(_backends._in_disk_cache(d))\n"
            "K = np.broadcast_to(2 * np.eye(6), (2, 3, 6, 6)).copy()\n"
            "nb.sum_and_invert(K, 0, np.ones(6), np.empty((3, 6, 6)), np.empty((3, 6, 6)), "
            "np.empty(3))\nprint(sum(d.stats.cache_hits.values()), sum(d.stats.cache_misses.values()))")
    env = {"NUMBA_CACHE_DIR": str(tmp_path)}
    first, _ = run_python(code, env)
    assert first.split()[0] == "False"
    assert first.split()[1:] == ["0", "1"]                 # compiled
    second, _ = run_python(code, env)
    assert second.split() == ["True", "1", "0"]            # loaded from the cache, not compiled


@needs_numba
@pytest.mark.slow
def test_compile_command_reaches_every_kernel():
    """``pkmstiff compile`` (pkmstiff.compile_kernels) calls every kernel of every interface
    function; in this checkout's cache they are usually there already (then it only loads)."""
    code = ("import io\nfrom pkmstiff.cli import main\nout = io.StringIO()\n"
            "assert main(['compile', '--json'], out=out) == 0\nprint(out.getvalue())")
    out, err = run_python(code)
    report = json.loads(out)
    assert report["not_reached"] == [] and report["seconds"] > 0
    assert (err == "") == (report["compiled"] == [])        # a compilation is announced


def test_workload_blocks_of_several_threads_end_in_any_order(policy):
    """A sweep's maps open workload blocks on several threads at once and end them in any order:
    the decision holds while any is open and is gone with the last (each block restoring the
    state it found left the process pinned, here to numpy, after an in-process sweep)."""
    import threading

    entered, leave_a, a_left = threading.Event(), threading.Event(), threading.Event()

    def block_a():
        with _backends.workload(10, ("inverse_kinematics",)):
            entered.set()
            leave_a.wait(30)
        a_left.set()

    with _backends.backend("numpy"):
        thread = threading.Thread(target=block_a)
        thread.start()
        assert entered.wait(30)
        with _backends.workload(10, ("inverse_kinematics",)) as choice:   # B, opened after A
            assert choice == "numpy" and _backends._pin == "numpy"
            leave_a.set()
            assert a_left.wait(30)
            assert _backends._pin == "numpy"                              # B still open
        thread.join(30)
    assert _backends._pin is None and _backends._pin_blocks == 0
