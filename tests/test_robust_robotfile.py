"""Hostile, huge and malformed robot files (issue 10, sections 2, 5 and 6): each gives one clear
:class:`RobotFileError` naming the file (and the chain, element and key where there is one), in
bounded time and memory, never a Python traceback or a silently wrong model.

Every reproducer is a variation of a shipped example written under ``tmp_path``. The limits of the
reader (``MAX_DEPTH``, ``MAX_ALIAS_EXPANSION``, ...) are read from :mod:`pkmstiff.robotfile`, so the
tests follow the documented values. Time and memory bounds are generous (10x to 1000x what a linear
reader needs, stated at each) so that they hold on a slow or loaded machine; no test is timed
tightly.
"""

from __future__ import annotations

import os
import re
import threading
import time
import tracemalloc
from pathlib import Path

import numpy as np
import pytest
import yaml

import pkmstiff
from pkmstiff import RobotFileError, model, robotfile
from pkmstiff._util import yamlio
from pkmstiff.cli import main
from pkmstiff.errors import InputError, ModelError

EXAMPLES = Path(__file__).resolve().parents[1] / "examples"
PUU = (EXAMPLES / "orthoglide_3puu.yaml").read_text(encoding="utf-8")
PRPAR = (EXAMPLES / "orthoglide_3prpar.yaml").read_text(encoding="utf-8")
ACTUATOR = "stiffness: 7907.66"  # element 0 of chain 'x' in both examples (the alias &chain)
LEG = "beam: {length: 310.25, material: aluminium, section: {circle: {diameter: 15.911}}}"

LOADERS = [yamlio._Loader] + ([yamlio._FastLoader] if yamlio._CParser else [])


@pytest.fixture(params=LOADERS, ids=lambda L: L.__name__)
def loader(request, monkeypatch):
    """Run a test with each YAML parser the reader may use (libyaml's, PyYAML's pure Python)."""
    monkeypatch.setattr(yamlio, "_LOADER", request.param)
    return request.param


def variant(text, old, new, count=1):
    assert old in text, old
    return text.replace(old, new, count)


def write(tmp_path, text, name="robot.yaml"):
    path = tmp_path / name
    path.write_text(text, encoding="utf-8")
    return path


def refused(path, *fragments, chain=None, element=None, key=None) -> RobotFileError:
    """Load ``path``; assert a one-line RobotFileError that starts with the file and names the
    chain, element and key given (as attributes and in the text) and contains ``fragments``."""
    with pytest.raises(RobotFileError) as info:
        pkmstiff.load(path)
    err = info.value
    text = str(err)
    assert text.startswith(str(path)) and err.file == str(path), text
    assert "\n" not in text and len(text) < 1000, text  # one bounded line
    for name, value, shown in (("chain", chain, f"chain {chain!r}"),
                               ("element", element, f"element {element}"),
                               ("key", key, f"key {key!r}")):
        if value is not None:
            assert getattr(err, name) == value and shown in text, text
    for f in fragments:
        assert f in text, text
    return err


def cli_refuses(path, capsys, *fragments):
    """``pkmstiff analyze PATH`` exits 2 with one ``pkmstiff: error:`` line, no traceback."""
    import io

    out = io.StringIO()
    status = main(["analyze", str(path), "--at", "0", "0", "0"], out=out)
    err = capsys.readouterr().err
    assert status == 2, err
    assert out.getvalue() == ""
    assert "Traceback" not in err and err.count("\n") == 1, err
    assert err.startswith("pkmstiff: error: ") and str(path) in err, err
    for f in fragments:
        assert f in err, err


# -- section 2: crashes with a traceback --------------------------------------------------------------
@pytest.mark.parametrize("digits", [401, 5000])  # float() overflows; int() refuses > 4,300 digits
def test_huge_integer_literal_is_out_of_range(tmp_path, capsys, loader, digits):
    path = write(tmp_path, variant(PUU, ACTUATOR, "stiffness: " + "9" * digits))
    refused(path, "out of the float range", f"<integer of {digits} digits>", chain="x", element=0,
            key="stiffness")
    cli_refuses(path, capsys, "out of the float range", "key 'stiffness'")


@pytest.mark.parametrize("literal", ["1.0e999", "-1.5e+400", "'7e999'"])
def test_overflowing_float_literal_is_out_of_range_not_inf(tmp_path, literal):
    # YAML reads 1.0e999 as inf; the message says which number is out of range, not "got inf"
    path = write(tmp_path, variant(PUU, ACTUATOR, "stiffness: " + literal))
    refused(path, "out of the float range", literal.strip("'"), chain="x", element=0,
            key="stiffness")


def test_infinity_and_nan_literals_still_refused(tmp_path):
    for literal in (".inf", "-.inf", ".nan"):
        path = write(tmp_path, variant(PUU, ACTUATOR, "stiffness: " + literal))
        refused(path, "expected a finite number", chain="x", element=0, key="stiffness")


@pytest.mark.parametrize("opening, closing", [("[", "]"), ("{a: ", "}")])
def test_deep_nesting_is_refused_before_recursion(tmp_path, capsys, loader, opening, closing):
    # 1,000 levels made the composer raise RecursionError; the limit is checked while composing
    path = write(tmp_path, variant(PUU, ACTUATOR,
                                   "stiffness: " + opening * 1000 + "1" + closing * 1000))
    refused(path, "nested too deeply", f"more than {robotfile.MAX_DEPTH} levels", "line 32")
    cli_refuses(path, capsys, "nested too deeply")


def test_nesting_limit_counts_levels_of_lists_and_mappings(tmp_path, loader):
    # the stiffness's value is at level 6 (document, chains, chain x, elements, element 0, value):
    # MAX_DEPTH - 5 nested lists there reach level MAX_DEPTH exactly and are composed (then refused
    # as not a number); one more list is level MAX_DEPTH + 1, refused as too deep
    depth = robotfile.MAX_DEPTH - 5
    path = write(tmp_path, variant(PUU, ACTUATOR, "stiffness: " + "[" * depth + "1" + "]" * depth))
    refused(path, "expected a number, got [[[", chain="x", element=0, key="stiffness")
    depth += 1
    path = write(tmp_path, variant(PUU, ACTUATOR, "stiffness: " + "[" * depth + "1" + "]" * depth))
    refused(path, "nested too deeply", f"line 32, column {len('        stiffness: ') + depth}")


def test_deeply_nested_spring_json(tmp_path, capsys):
    (tmp_path / "leg.json").write_text("[" * 100_000 + "]" * 100_000, encoding="utf-8")
    path = write(tmp_path, variant(PUU, LEG, "file: leg.json"))
    refused(path, "spring file", "leg.json", "nested too deeply", key="springs.leg.file")
    cli_refuses(path, capsys, "nested too deeply")


def test_spring_json_depth_ignores_brackets_in_strings(tmp_path):
    # brackets inside strings (and escaped quotes) do not count as nesting
    K = np.diag([1e4, 1e4, 1e4, 1e8, 1e8, 1e8]).tolist()
    import json

    text = json.dumps({"note": "[" * 500 + '\\" {{{', "stiffness": K})
    (tmp_path / "leg.json").write_text(text, encoding="utf-8")
    robot = pkmstiff.load(write(tmp_path, variant(PUU, LEG, "file: leg.json")))
    block = next(b for b in robot.chains[0].springs if b.name == "leg")
    np.testing.assert_array_equal(block.stiffness, K)  # exact: read, symmetric already


def test_spring_json_huge_integer(tmp_path):
    import json

    K = np.eye(6).tolist()
    text = json.dumps({"stiffness": K}).replace("1.0", "9" * 5000, 1)
    (tmp_path / "leg.json").write_text(text, encoding="utf-8")
    refused(write(tmp_path, variant(PUU, LEG, "file: leg.json")), "out of the float range",
            "<integer of 5000 digits>", key="springs.leg.file")


@pytest.mark.parametrize("material, got", [("[1, 2]", "list [1, 2]"),
                                           ("{E: 70000, G: 26000}", "dict {'E': 70000"),
                                           ("", "an empty value (null)")])
def test_material_must_be_a_name(tmp_path, capsys, material, got):
    # a material is a name from materials: (docs/robot-file.md); [1, 2] was "unhashable type"
    path = write(tmp_path, variant(PUU, "material: aluminium, section: {circle",
                                   f"material: {material}, section: {{circle"))
    refused(path, "material must be the name of a material defined under materials:", got,
            "defined materials: aluminium", key="springs.leg.beam.material")
    cli_refuses(path, capsys, "material must be the name")


def test_unhashable_values_where_names_are_expected(tmp_path):
    path = write(tmp_path, variant(PRPAR, "axis: rz, length", "axis: [rz], length"))
    refused(path, "parallelogram axis must be one of ry, rz, got ['rz']", chain="x", element=5,
            key="parallelogram.axis")
    path = write(tmp_path, variant(PUU, "- spring: leg", "- spring: [leg]"))
    refused(path, "unknown spring ['leg']", chain="x", element=6, key="spring")
    path = write(tmp_path, variant(PUU, "material: aluminium, section: {circle",
                                   "model: [a], material: aluminium, section: {circle"))
    refused(path, "unknown beam model ['a']", key="springs.leg.beam.model")


@pytest.mark.skipif(not os.path.exists("/dev/zero"), reason="no /dev/zero")
def test_dev_zero_is_refused_at_once(capsys):
    # it was read until a MemoryError at 2.6 GB; now refused before reading anything
    tracemalloc.start()
    try:
        with pytest.raises(RobotFileError, match="it is a device, not a file") as info:
            pkmstiff.load("/dev/zero")
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    assert info.value.file == "/dev/zero"
    assert peak < 16 * 2**20  # nothing read: far below the 64 MiB a bounded read could take
    cli_refuses("/dev/zero", capsys, "device")


def test_file_larger_than_the_limit(tmp_path):
    path = tmp_path / "big.yaml"
    with open(path, "wb") as fh:  # sparse: no disk used, refused from its size before reading
        fh.truncate(robotfile.MAX_FILE_BYTES + 2**20)
    refused(path, "it has 65.0 MiB, more than 64.0 MiB", "MAX_FILE_BYTES")


def test_pipe_is_read_up_to_the_limit(tmp_path, monkeypatch):
    if not hasattr(os, "mkfifo"):
        pytest.skip("no named pipes")
    fifo = tmp_path / "robot.fifo"

    def feed(data):
        os.mkfifo(fifo)

        def writer():
            try:
                with open(fifo, "wb") as fh:
                    fh.write(data)
            except BrokenPipeError:  # the reader stopped at its limit
                pass

        thread = threading.Thread(target=writer, daemon=True)
        thread.start()
        return thread

    thread = feed(PUU.encode())  # a pipe (<(generate), /dev/stdin) holding a robot file reads
    assert pkmstiff.load(fifo).name == "Orthoglide 3-PUU"
    thread.join(10)
    os.unlink(fifo)
    # a pipe that goes on past the limit (set small here) is refused after limit + 1 bytes
    monkeypatch.setattr(yamlio, "MAX_FILE_BYTES", 10_000)
    thread = feed(PUU.encode() * 10)
    refused(fifo, "larger than 10,000 bytes")
    thread.join(10)


# -- section 5: hostile and huge files ---------------------------------------------------------------
def alias_bomb(levels: int, fan: int = 9) -> str:
    """The issue's 690-byte bomb: anchors a0..a<levels>, each a list of ``fan`` aliases of the
    previous, in the description, and ``stiffness: *a<levels>``."""
    lines = [f"  a0: &a0 [{', '.join(['1'] * fan)}]"]
    lines += [f"  a{k}: &a{k} [{', '.join([f'*a{k - 1}'] * fan)}]" for k in range(1, levels + 1)]
    head, rest = PUU.split("units:", 1)
    head = head[:head.index("description:")] + "description:\n" + "\n".join(lines) + "\n"
    return variant(head + "units:" + rest, ACTUATOR, f"stiffness: *a{levels}")


def bounded(fn, seconds, megabytes):
    """Run fn(); assert it took less than ``seconds`` and its peak traced memory is below
    ``megabytes`` (tracemalloc: Python and numpy allocations)."""
    tracemalloc.start()
    t0 = time.perf_counter()
    try:
        fn()
    finally:
        elapsed = time.perf_counter() - t0
        peak = tracemalloc.get_traced_memory()[1] / 2**20
        tracemalloc.stop()
    assert elapsed < seconds, elapsed
    assert peak < megabytes, peak


@pytest.mark.parametrize("levels", [7, 8, 12])
def test_alias_bomb_is_refused_quickly(tmp_path, capsys, loader, levels):
    # 7 levels took 5.2 s and 1.3 GB (the error message repr'd 9^8 values), 8 levels 43 s and then
    # MemoryError. Refused while composing: a linear reader takes milliseconds for this 3 kB file;
    # the bounds (5 s, 50 MB) are 100x that and far below the old cost
    path = write(tmp_path, alias_bomb(levels))
    bounded(lambda: refused(path, "YAML aliases expand to more than", "alias bomb"), 5, 50)
    cli_refuses(path, capsys, "alias bomb")


def test_alias_expansion_below_the_limit_gives_a_short_message(tmp_path, loader):
    # 9^5 = 59,049 values (the chains y and z reuse chain x's elements: 3 times that in all): under
    # the limit, so the reader sees the value and refuses it as a stiffness, quoting it in at most
    # ~120 characters instead of the ~180 kB of its repr
    path = write(tmp_path, alias_bomb(4))
    err = {}
    bounded(lambda: err.setdefault("e", refused(path, "expected a number, got [[[", chain="x",
                                                element=0, key="stiffness")), 5, 100)
    assert len(err["e"].reason) < 250


def test_merge_key_bomb_is_refused(tmp_path, loader):
    # merge keys copy the merged mapping's entries; the expansion count covers them too
    lines = ["  m0: &m0 {" + ", ".join(f"k{i}: 1" for i in range(9)) + "}"]
    lines += [f"  m{k}: &m{k} {{<<: [{', '.join([f'*m{k - 1}'] * 9)}]}}" for k in range(1, 9)]
    head, rest = PUU.split("units:", 1)
    head = head[:head.index("description:")] + "description:\n" + "\n".join(lines) + "\n"
    path = write(tmp_path, head + "units:" + rest)
    bounded(lambda: refused(path, "YAML aliases expand to more than"), 5, 50)


def test_recursive_alias_is_refused(tmp_path, loader):
    # &a [*a] is a list containing itself: any walk of it would recurse forever
    path = write(tmp_path, variant(PUU, "fixed: {tx: 310.25}", "fixed: &loop [*loop]"))
    refused(path, "alias *loop is used inside the value of its own anchor &loop", "line ")


def test_shipped_examples_are_within_the_alias_limit():
    for path in sorted(EXAMPLES.glob("*.yaml")):
        robotfile.read_yaml(path)  # no error: the limits are far above what real files use


def test_many_chains_read_in_linear_time(tmp_path, monkeypatch):
    # 1,000 chains took 8.5 s and 10,000 did not finish in 200 s: Robot.length_scale (a sum over
    # all chains) was evaluated once per chain. Count the per-chain work instead of timing it:
    # linear means a bounded number of Chain.length_scale calls per chain
    data = yaml.safe_load(PUU)
    template = data["chains"][0]
    n = 60
    data["chains"] = [dict(template, name=f"c{i}") for i in range(n)]
    calls = {"n": 0}
    original = model.Chain.length_scale

    def counted(self):
        calls["n"] += 1
        return original(self)

    monkeypatch.setattr(model.Chain, "length_scale", counted)
    robot = robotfile.robot_from_dict(data, source="many.yaml")
    assert len(robot.chains) == n
    assert calls["n"] <= 3 * n, calls  # was n * (n + 1)


def test_many_unused_springs_read_in_bounded_time(tmp_path):
    # 2,000 unused springs (the issue had 100,000, > 20 s): a few ms expected on any machine at
    # the measured ~0.2 ms per spring (parsing and building); 30 s is > 50x that
    springs = "\n".join(f"  s{i}: {{beam: {{length: {100 + i}, material: aluminium, section: "
                        f"{{circle: {{diameter: 10}}}}}}}}" for i in range(2000))
    path = write(tmp_path, variant(PUU, "springs:\n", "springs:\n" + springs + "\n"))
    t0 = time.perf_counter()
    robot = pkmstiff.load(path)
    assert time.perf_counter() - t0 < 30
    assert [b.name for b in robot.chains[0].springs if b.kind == "spring"] == ["foot", "leg"]


def test_unknown_spring_lists_a_bounded_number_of_names(tmp_path):
    springs = "\n".join(f"  s{i}: {{stiffness: [[1,0,0,0,0,0],[0,1,0,0,0,0],[0,0,1,0,0,0],"
                        f"[0,0,0,1,0,0],[0,0,0,0,1,0],[0,0,0,0,0,1]]}}" for i in range(300))
    text = variant(variant(PUU, "springs:\n", "springs:\n" + springs + "\n"), "- spring: leg",
                   "- spring: lge")
    err = refused(write(tmp_path, text), "unknown spring 'lge'", "(302 in all)", chain="x",
                  element=6, key="spring")
    assert len(str(err)) < 500


def test_chain_with_too_many_variables(tmp_path, capsys):
    # a short file can describe a chain of thousands of springs, whose dense model matrices grow
    # with the square of its variables: refused from the element count, before building
    n = robotfile.MAX_CHAIN_VARIABLES // 6 + 1
    text = variant(PUU, "      - spring: leg\n", "      - spring: leg\n" * n)
    path = write(tmp_path, text)
    refused(path, "variables", f"more than the limit of {robotfile.MAX_CHAIN_VARIABLES:,}",
            chain="x", key="elements")
    cli_refuses(path, capsys, "variables")


def test_chain_variables_at_the_limit_are_counted_exactly():
    elements = yaml.safe_load(PRPAR)["chains"][0]["elements"]
    # actuator 2, spring 6, passive ry 1, parallelogram 7 (q + 6-dof spring), passive ry 1
    assert robotfile._chain_size(elements)[1] == 2 + 6 + 1 + 7 + 1
    robot = pkmstiff.load(EXAMPLES / "orthoglide_3prpar.yaml")
    assert robot.chains[0].n_vars == 17


def test_all_chains_model_memory_is_bounded(tmp_path, monkeypatch):
    monkeypatch.setattr(robotfile, "MAX_MODEL_BYTES", 10_000)  # three example chains exceed it
    refused(write(tmp_path, PUU), "model matrices would take about", key="chains")


def test_huge_values_are_quoted_briefly(tmp_path):
    path = write(tmp_path, variant(PUU, "- passive: [ry, rz]", "- passive: " + "x" * 100_000, 1))
    err = refused(path, "unknown axis 'xxx", chain="x", element=4, key="passive")
    assert len(str(err)) < 400
    long_key = "k" * 1000  # YAML allows implicit keys of at most 1024 characters
    path = write(tmp_path, variant(PUU, "units: {length: mm, force: N}",
                                   f"units: {{length: mm, force: N, {long_key}: 1}}"))
    assert len(str(refused(path, "unknown key 'kkk"))) < 600


# -- section 6: messages a user can act on -----------------------------------------------------------
def test_builder_errors_name_the_file_and_key(tmp_path, monkeypatch):
    # the model's own check (chain 'x', element 5: parallelogram bar stiffness must be symmetric
    # positive definite) named no file or key; forced here, since the reader's checks of the bar
    # usually catch a bad matrix first
    def parallelogram_joint(self, *args, **kw):
        raise ModelError("parallelogram bar stiffness must be symmetric positive definite",
                         chain=self.name, element=len(self._elements))

    monkeypatch.setattr(model.ChainBuilder, "parallelogram_joint", parallelogram_joint)
    err = refused(write(tmp_path, PRPAR), "parallelogram bar stiffness must be symmetric positive "
                  "definite (spring 'bar')", chain="x", element=5, key="parallelogram.bar")
    assert str(err).count("element 5") == 1


def test_builder_input_errors_name_the_file_and_key(tmp_path, monkeypatch):
    def passive(self, *args, **kw):
        raise InputError(f"chain {self.name!r}, element {len(self._elements)}: boom",
                         argument="axes")

    monkeypatch.setattr(model.ChainBuilder, "passive", passive)
    err = refused(write(tmp_path, PUU), ": boom", chain="x", element=4, key="passive")
    assert str(err).count("chain 'x'") == 1  # the builder's own place is not repeated


def test_graded_bar_matrix_our_error_or_a_valid_robot(tmp_path):
    # a bar stiffness positive definite after scaling by its diagonal (the reader's test) but
    # spanning 12 decades, where an unscaled eigenvalue may come out <= 0 in floating point:
    # depending on the LAPACK build, the model refuses it (then with file and key) or accepts it
    rng = np.random.default_rng(0)
    A = rng.standard_normal((6, 6))
    w, V = np.linalg.eigh(A @ A.T)
    S = V @ np.diag(np.r_[3e-11 * w[-1], w[1:]]) @ V.T  # scaled condition ~ 3e10 < 1e12
    d = np.sqrt(np.diag(S))
    S = S / np.outer(d, d)
    scale = 10.0 ** np.array([-6, -3, 0, 2, 4, 6])
    K = 0.5 * (np.outer(scale, scale) * S + (np.outer(scale, scale) * S).T)
    rows = yaml.safe_dump(K.tolist(), default_flow_style=True).strip()
    text = variant(PRPAR, "  bar:    #", f"  rod: {{stiffness: {rows}}}\n  bar:    #")
    text = variant(text, "bar: bar}", "bar: rod}")
    path = write(tmp_path, text)
    try:
        robot = pkmstiff.load(path)
    except RobotFileError as err:
        assert err.file == str(path) and err.chain == "x" and err.element == 5, err
        assert err.key is not None and err.key.startswith("parallelogram"), err
    else:
        assert robot.chains[0].elements[5].kind == "parallelogram"


def test_extreme_but_finite_values_in_the_reader(tmp_path):
    # E: 5e-324 gave NaN downstream (issue section 3); the reader sees the beam's compliance
    # overflow and says which spring and values
    path = write(tmp_path, variant(PUU, "E: 70000", "E: 5.0e-324"))
    refused(path, "compliance is not finite", "E = 4.94066e-324", key="springs.foot.beam")
    path = write(tmp_path, variant(PUU, "diameter: 15.911", "diameter: 1.0e+200"))
    refused(path, "overflows the float range", "diameter = 1e+200",
            key="springs.leg.beam.section.circle")
    path = write(tmp_path, variant(PRPAR, "width: 199.256", "width: 1.0e-300"))
    refused(path, "cannot build the chain's model", chain="x", element=5, key="parallelogram")


def test_nul_byte_is_one_line_with_line_and_column(tmp_path, capsys):
    # was two lines ending 'in "<unicode string>", position 200'
    lines = PUU.splitlines(keepends=True)
    lines[4] = lines[4][:10] + "\0" + lines[4][10:]
    path = write(tmp_path, "".join(lines))
    refused(path, "invalid YAML at line 5, column 11", "NUL")
    cli_refuses(path, capsys, "line 5, column 11")
    path = write(tmp_path, variant(PUU, "name: Orthoglide", "name: Ortho\x07glide"))
    refused(path, "invalid YAML at line 2, column 12", "U+0007")


def test_yaml_syntax_errors_are_one_line(tmp_path, loader):
    cases = [
        (variant(PUU, "base: {tz: 80.0}", "base: [{tz: 80.0}"), r"line 3\d, column \d+: .*flow"),
        (variant(PUU, "  - name: x", "\t- name: x"), r"line \d+, column 1: .*tab"),
        (PUU + "\n---\nfoo: 1\n", r"expected a single document .* but found another document"),
        (variant(PUU, "base: {tz: 80.0}", "base: &chain {tz: 80.0}"), r"duplicate anchor 'chain'"),
        (variant(PUU, "elements: *chain", "elements: *chian"), r"undefined alias 'chian'"),
    ]
    for text, pattern in cases:
        err = refused(write(tmp_path, text), "invalid YAML at line ")
        assert re.search(pattern, str(err)), str(err)


@pytest.mark.parametrize("value, tag", [("2001-02-30", "timestamp"), ("!!float abc", "float"),
                                        ("!!bool maybe", "bool"), ("!!int abc", "int"),
                                        ("!!timestamp xyz", "timestamp")])
def test_values_yaml_cannot_construct(tmp_path, loader, value, tag):
    # these raised Python's ValueError / KeyError / AttributeError from inside PyYAML
    path = write(tmp_path, variant(PUU, "name: Orthoglide 3-PUU", f"name: {value}"))
    refused(path, "invalid YAML at line 2, column 7: cannot read", f"as !!{tag}")


def test_null_values_are_named_as_empty(tmp_path):
    # "got NoneType" said nothing a user wrote; a YAML null is an empty value
    refused(write(tmp_path, variant(PUU, ACTUATOR, "stiffness:")),
            "expected a number, got an empty value (null)", chain="x", element=0, key="stiffness")
    refused(write(tmp_path, variant(PUU, "springs:\n", "springs:\n  bad:\n")),
            "spring 'bad' must be a mapping (key: value), got an empty value (null)",
            key="springs.bad")
    refused(write(tmp_path, variant(PUU, "units: {length: mm, force: N}", "units:")),
            "units must be a mapping (key: value), got an empty value (null)", key="units")


def test_both_parsers_read_the_examples_identically():
    if len(LOADERS) < 2:
        pytest.skip("PyYAML without libyaml")
    for path in sorted(EXAMPLES.glob("*.yaml")):
        text = path.read_text(encoding="utf-8")
        assert yaml.load(text, Loader=yamlio._Loader) == yaml.load(
            text, Loader=yamlio._FastLoader)
