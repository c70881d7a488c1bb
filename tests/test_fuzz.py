"""Property-based fuzzing of the whole pipeline (issue 10): mutated robot files and CLI arguments.

The contract under test, for ANY input: pkmstiff either raises one of its own errors
(:class:`pkmstiff.PkmstiffError`, whose message is a single readable line) or returns a valid result,
that is finite, symmetric and positive semi-definite; and it does so in bounded time and memory.

Mutations start from the parsed YAML of the shipped examples: one or a few leaves (numbers, strings,
lists, mappings) are replaced by adversarial values (extreme finite numbers, subnormals, huge
integers, NaN text, wrong types, empty containers, deep nesting), scaled by extreme factors, or
deleted. CLI fuzzing draws argument lists for ``pkmstiff analyze`` and ``pkmstiff map`` from
valid and invalid tokens. Example counts are kept small enough for CI (a few seconds each); run
with ``--hypothesis-seed`` / ``HYPOTHESIS_PROFILE`` for longer sessions.
"""

from __future__ import annotations

import contextlib
import copy
import io
import json
import math
import re
import time
import tracemalloc
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import pkmstiff
from pkmstiff import cli
from pkmstiff.robotfile import read_robot_dict

EXAMPLES = Path(__file__).resolve().parents[1] / "examples"
#: shipped examples and a pose inside each one's workspace (from the files' own descriptions)
CASES = {
    "orthoglide_3puu.yaml": ([0.0, 0.0, 0.0], [10.0, -20.0, 15.0]),
    "orthoglide_3prpar.yaml": ([0.0, 0.0, 0.0], [-15.0, 10.0, 20.0]),
    "orthoglide_3puu_links.yaml": ([0.0, 0.0, 0.0], [10.0, -20.0, 15.0]),
    "serial_arm.yaml": ([700.0, 100.0, 350.0], [650.0, 50.0, 400.0]),
    "gough_stewart_6ups.yaml": ([0.0, 0.0, 700.0], [10.0, -5.0, 720.0]),
}
EPS = np.finfo(float).eps

#: generous bounds, not timings: a linear reader and one posture take milliseconds to ~1 s, and the
#: slowest legitimate case seen, a loaded solve that halves its load step 12 times before it reports
#: non-convergence, ~3 s here (up to 30 s under tracemalloc on a loaded machine; the first call of a
#: compiled kernel may compile for tens of seconds, so the kernels are warmed up in the fixture
#: below); a hang or a blow-up (the issue's alias bomb took 43 s and 3 GB, 10,000 chains > 200 s)
#: exceeds them by orders of magnitude
TIME_LIMIT_S = 90.0
MEMORY_LIMIT_B = 400 * 2**20

ADVERSARIAL = st.sampled_from([
    0, -1, 1e-300, -1e-300, 5e-324, 1e-308, 1e300, 1.7e308, -1.7e308, 3.1025e14, 10**401, 10**5000,
    float("nan"), float("inf"), "nan", "1e999", "-inf", "foo", "", "90deg", "1e3 rad", None, True,
    [], {}, [1, 2], [[1, 2], [3]], {"a": 1}, [[[[[[[[[[1]]]]]]]]]], "\x00", "\u202e",
])
EXTREME = st.sampled_from([0.0, -1.0, 5e-324, 1e-308, 1e-300, 1e-30, 1e30, 1e300, 1.7e308,
                           3.1025e14, 10**401])
FACTORS = st.sampled_from([-1.0, 0.0, 1e-300, 1e-30, 1e-12, 1e-3, 1e3, 1e12, 1e30, 1e300])


@pytest.fixture(scope="module", autouse=True)
def warm_kernels():
    """One analysis of each example first, so that a one-time kernel compilation does not count in
    the time bound of the first fuzzed example."""
    for name, (p, _) in CASES.items():
        robot = pkmstiff.load(EXAMPLES / name)
        post = robot.posture(p)
        robot.stiffness(post)
        if name == "orthoglide_3puu.yaml":
            robot.loaded(post, wrench=[10.0, 0, 0, 0, 0, 0])


def _leaves(node, path=()):
    """Every (path, value) of a parsed YAML document; containers are leaves too (they can be
    replaced whole)."""
    yield path, node
    if isinstance(node, dict):
        for k, v in node.items():
            yield from _leaves(v, path + (k,))
    elif isinstance(node, list):
        for i, v in enumerate(node):
            yield from _leaves(v, path + (i,))


def _set(doc, path, value, delete=False):
    node = doc
    for k in path[:-1]:
        node = node[k]
    if delete:
        del node[path[-1]]
    else:
        node[path[-1]] = value


@st.composite
def mutated_robot(draw):
    name = draw(st.sampled_from(sorted(CASES)))
    doc = copy.deepcopy(read_robot_dict(EXAMPLES / name))
    for _ in range(draw(st.integers(1, 3))):
        leaves = [lv for lv in _leaves(doc) if lv[0]]
        numbers = [lv for lv in leaves if isinstance(lv[1], (int, float))
                   and not isinstance(lv[1], bool)]
        how = draw(st.sampled_from(["scale", "scale", "extreme", "replace", "delete"]))
        pool = numbers if how in ("scale", "extreme") and numbers else leaves
        path, value = pool[draw(st.integers(0, len(pool) - 1))]
        if how == "scale" and pool is numbers:
            _set(doc, path, value * draw(FACTORS))
        elif how == "extreme" and pool is numbers:
            _set(doc, path, draw(EXTREME))
        elif how == "delete":
            _set(doc, path, None, delete=True)
        else:
            _set(doc, path, copy.deepcopy(draw(ADVERSARIAL)))  # never share (cycles)
    which = draw(st.integers(0, 1))
    return name, doc, CASES[name][which]


def _assert_valid_stiffness(result, L):
    """Finite, symmetric, positive semi-definite in twist units scaled by the length scale L (so
    that force and moment entries are comparable). Round-off bound: a K assembled from the chain
    terms carries relative errors ~ n eps cond-free in its entries, so asymmetry and negative
    eigenvalues are allowed up to 100 * 6 * eps times the largest scaled entry (a factor 100 of
    headroom over the summation of a few dozen terms)."""
    K = np.asarray(result.stiffness)
    assert np.isfinite(K).all(), "non-finite stiffness returned without an error"
    s = np.array([1, 1, 1, 1 / L, 1 / L, 1 / L])
    Ks = K * s[:, None] * s[None, :]
    top = np.abs(Ks).max()
    tol = 100 * 6 * EPS * top
    assert np.abs(Ks - Ks.swapaxes(-1, -2)).max() <= tol
    lam = np.linalg.eigvalsh(0.5 * (Ks + Ks.swapaxes(-1, -2)))
    assert lam.min() >= -tol, f"indefinite stiffness returned as valid: {lam}"
    if not np.any(result.singular):
        assert np.isfinite(result.compliance).all()


def _run_bounded(fn):
    """``fn()`` run under tracemalloc; fail beyond the time and memory bounds."""
    tracemalloc.start()
    t0 = time.perf_counter()
    try:
        return fn()
    finally:
        elapsed = time.perf_counter() - t0
        _, peak = tracemalloc.get_traced_memory()
        tracemalloc.stop()
    assert elapsed < TIME_LIMIT_S, f"took {elapsed:.1f} s"
    assert peak < MEMORY_LIMIT_B, f"peak traced memory {peak / 2**20:.0f} MiB"


def _analyse(doc, pose):
    try:
        robot = pkmstiff.robot_from_dict(doc, source="fuzzed.yaml")
        post = robot.posture(pose)
        result = robot.stiffness(post)
    except pkmstiff.PkmstiffError as exc:
        _assert_readable(exc)
        return
    _assert_valid_stiffness(result, robot.length_scale)
    if np.any(result.singular):
        return
    try:
        loaded = robot.loaded(post, wrench=[20.0, -10.0, 5.0, 0.0, 0.0, 0.0])
    except pkmstiff.PkmstiffError as exc:
        _assert_readable(exc)
        return
    assert np.isfinite(loaded.stiffness).all()
    assert np.isfinite(loaded.displacement).all()


def _assert_readable(exc):
    text = str(exc)
    assert text and len(text) < 2000, f"unreadable message ({len(text)} characters)"


@settings(max_examples=80, deadline=None, derandomize=True,
          suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large])
@given(mutated_robot())
def test_mutated_robot_files_give_our_error_or_a_valid_result(case):
    name, doc, pose = case
    _run_bounded(lambda: _analyse(doc, pose))


#: preloaded examples and poses inside their workspaces
PRELOAD_CASES = {
    "orthoglide_3puu_cable.yaml": ([0.0, 0.0, 0.0], [10.0, -20.0, 15.0]),
    "pretensioned_string.yaml": ([0.0, 0.0, 0.0], [0.0, 5.0, -3.0]),
}


@st.composite
def mutated_preloads(draw):
    """A preloaded example whose preloads (and maybe one more number) are scaled or replaced by
    extreme values."""
    name = draw(st.sampled_from(sorted(PRELOAD_CASES)))
    doc = copy.deepcopy(read_robot_dict(EXAMPLES / name))
    preloads = [path for path, v in _leaves(doc) if path and path[-1] == "preload"]
    for path in preloads:
        if draw(st.booleans()):
            value = dict(_leaves(doc))[path]
            _set(doc, path, draw(st.one_of(EXTREME, FACTORS.map(lambda f: f * value))))
    if draw(st.booleans()):
        numbers = [lv for lv in _leaves(doc) if lv[0] and isinstance(lv[1], (int, float))
                   and not isinstance(lv[1], bool)]
        path, value = numbers[draw(st.integers(0, len(numbers) - 1))]
        _set(doc, path, value * draw(FACTORS))
    return name, doc, PRELOAD_CASES[name][draw(st.integers(0, 1))]


@settings(max_examples=30, deadline=None, derandomize=True,
          suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large])
@given(mutated_preloads())
def test_mutated_preloads_give_our_error_or_a_valid_result(case):
    name, doc, pose = case
    _run_bounded(lambda: _analyse(doc, pose))


# -- the command line ------------------------------------------------------------------------------
NUMBER_TOKENS = st.sampled_from(["0", "1", "-1", "10", "0.5", "-1e3", "1e308", "1e-320", "nan",
                                 "inf", "-inf", "x", "", "1e999", "3" * 400])


@st.composite
def analyze_args(draw):
    name = draw(st.sampled_from(sorted(CASES)))
    pose = CASES[name][0]
    at = [draw(st.one_of(st.just(str(v)), NUMBER_TOKENS)) for v in pose]
    args = ["analyze", str(EXAMPLES / name), "--at", *at]
    if draw(st.booleans()):
        args += ["--rotation", *[draw(NUMBER_TOKENS) for _ in range(3)]]
    if draw(st.booleans()):
        load = draw(st.sampled_from(["--wrench", "--displacement"]))
        args += [load, *[draw(st.one_of(st.just("0"), NUMBER_TOKENS)) for _ in range(6)]]
        if draw(st.booleans()):
            args += ["--steps", draw(st.sampled_from(["-1", "0", "1", "3", "2.5", "99999999", "x"]))]
        if draw(st.booleans()):
            args += ["--method", draw(st.sampled_from(["newton", "fixed-point", "bogus"]))]
    if draw(st.booleans()):
        args.append("--json")
    return args


def _assert_clean_exit(args, status, err):
    """Exit 0, or 2/3 with a message and no traceback."""
    assert status in (0, 2, 3), (args, status, err)
    assert "Traceback" not in err
    assert status == 0 or err.strip(), "non-zero exit without a message"


def _cli(args):
    """Exit status of ``pkmstiff ARGS`` run in-process; argparse's usage errors exit 2 through
    SystemExit. Any other exception escaping ``main`` would be a traceback for the user."""
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stderr(err):
        try:
            status = cli.main(args, out=out)
        except SystemExit as exc:
            status = exc.code
    return status, out.getvalue(), err.getvalue()


@settings(max_examples=60, deadline=None, derandomize=True,
          suppress_health_check=[HealthCheck.too_slow, HealthCheck.function_scoped_fixture])
@given(analyze_args())
def test_analyze_arguments_give_a_usage_error_or_a_result(args):
    status, out, err = _run_bounded(lambda: _cli(args))
    _assert_clean_exit(args, status, err)
    if status == 0:
        assert not re.search(r"\bnan\b|\binf\b", out.lower()), "NaN/inf printed as a result"
        if "--json" in args:
            doc = json.loads(out)  # strict JSON: no NaN (allow_nan=False in the CLI)
            assert np.isfinite(np.array(doc["stiffness"])).all()


@settings(max_examples=30, deadline=None, derandomize=True,
          suppress_health_check=[HealthCheck.too_slow, HealthCheck.function_scoped_fixture])
@given(st.lists(st.sampled_from(["--n", "2", "0", "-3", "3000", "1e9", "x", "--plane", "z=0", "=0",
                                 "z", "q=1", "--box", "-10", "10", "nan", "--index", "c_tran_max",
                                 "bogus", "--chunk", "1", "--no-progress"]),
                min_size=0, max_size=8))
def test_map_arguments_give_a_usage_error_or_a_result(tmp_path_factory, tokens):
    out_dir = tmp_path_factory.mktemp("map")
    args = ["map", str(EXAMPLES / "orthoglide_3puu.yaml"), *tokens, "-o", str(out_dir / "m.npz")]
    status, _, err = _run_bounded(lambda: _cli(args))
    _assert_clean_exit(args, status, err)


def test_the_fuzz_contract_can_fail():
    """The checks above are not vacuous: an indefinite matrix and a NaN matrix are caught."""
    class Fake:
        singular = np.array(False)
        compliance = np.eye(6)

    bad = Fake()
    bad.stiffness = np.diag([1.0, 1, 1, 1, 1, -1e-3])
    with pytest.raises(AssertionError, match="indefinite"):
        _assert_valid_stiffness(bad, 100.0)
    bad.stiffness = np.full((6, 6), math.nan)
    with pytest.raises(AssertionError, match="non-finite"):
        _assert_valid_stiffness(bad, 100.0)
