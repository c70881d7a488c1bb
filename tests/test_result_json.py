"""Results that leave Python: ``StiffnessResult.to_dict`` / ``save`` and ``LoadedResult.to_dict`` /
``save`` give the JSON of ``pkmstiff analyze --json`` (docs/json-output.md), checked against the
command's own output for the same inputs (byte for byte), against the documented keys, and for a
batch against the single-posture documents."""

from __future__ import annotations

import io
import json
import re
from pathlib import Path

import numpy as np
import pytest

import pkmstiff
from pkmstiff.cli import main
from pkmstiff.errors import InputError, PkmstiffError
from pkmstiff.loaded.segments import LINK_TOL
from pkmstiff.stiffness import StiffnessResult

ROOT = Path(__file__).resolve().parents[1]
EXAMPLES = ROOT / "examples"
HINGE_YAML = """\
format: pkmstiff/1
name: Hinge ø
springs:
  s:
    stiffness: [[1000, 0, 0, 0, 0, 0], [0, 2000, 0, 0, 0, 0], [0, 0, 3000, 0, 0, 0],
                [0, 0, 0, 4e5, 0, 0], [0, 0, 0, 0, 5e5, 0], [0, 0, 0, 0, 0, 6e5]]
chains:
  - name: only
    elements:
      - fixed: {tx: 100}
      - spring: s
      - passive: rz
"""


def cli_text(robot_file, at, rotation=(0, 0, 0), *extra) -> str:
    """``pkmstiff analyze ROBOT --at .. --rotation .. EXTRA --json``: its standard output."""
    out = io.StringIO()
    argv = ["analyze", str(robot_file), "--at", *map(str, at), "--rotation", *map(str, rotation),
            *map(str, extra), "--json"]
    assert main(argv, out=out) == 0
    return out.getvalue()


def library(robot_file, at, rotation=(0, 0, 0), **loaded):
    """(robot, unloaded result, loaded result or None) as ``analyze`` computes them (the CLI's
    steps: 1 for a displacement, 5 for a wrench)."""
    robot = pkmstiff.load(robot_file)
    posture = robot.posture(np.array(at, dtype=float), np.array(rotation, dtype=float))
    result = robot.stiffness(posture)
    if not loaded:
        return robot, result, None
    steps = 1 if "displacement" in loaded else 5
    return robot, result, robot.loaded(posture, steps=loaded.pop("steps", steps),
                                       method="newton", link_tol=LINK_TOL, **loaded)


@pytest.fixture(autouse=True)
def _on_every_backend(every_backend):
    """Each test on each backend, pinned: the command and the library then take the same
    kernels (the automatic choice may change between two calls of one process)."""


@pytest.fixture
def hinge(tmp_path):
    path = tmp_path / "hinge.yaml"
    path.write_text(HINGE_YAML, encoding="utf-8")
    return path


# -- the same document as the command ---------------------------------------------------------------
@pytest.mark.parametrize("name, at, rotation", [
    ("orthoglide_3puu.yaml", (0, 0, 0), (0, 0, 0)),
    ("orthoglide_3puu.yaml", (10, -20, 30), (0, 0, 0)),
    ("gough_stewart_6ups.yaml", (5, -10, 600), (0.1, 0, -0.05)),
    ("serial_arm.yaml", (700, 100, 350), (0, 0, 0)),
    ("orthoglide_3prpar.yaml", (0, 0, 0), (0, 0, 0)),
])
def test_unloaded_save_is_the_cli_output(tmp_path, name, at, rotation):
    _, result, _ = library(EXAMPLES / name, at, rotation)
    path = result.save(tmp_path / "result.json")
    assert path == tmp_path / "result.json"
    text = path.read_text(encoding="utf-8")
    assert text == cli_text(EXAMPLES / name, at, rotation)          # byte for byte
    assert json.loads(text) == result.to_dict()
    assert "NaN" not in text and "Infinity" not in text


def test_singular_result_and_a_non_ascii_name(tmp_path, hinge):
    _, result, _ = library(hinge, (100, 0, 0))
    doc = result.to_dict()
    assert doc["compliance"] is None and doc["rank"] == 5
    assert doc["unconstrained"] == [[0.0, 0.0, 0.0, 0.0, 0.0, 1.0]]
    text = result.save(tmp_path / "hinge.json").read_text(encoding="utf-8")
    assert text == cli_text(hinge, (100, 0, 0))
    assert json.loads(text)["robot"] == "Hinge ø"


@pytest.mark.parametrize("name, at, mode, values, steps", [
    ("orthoglide_3puu.yaml", (0, 0, 0), "displacement", (0.5, 0.5, 0.5, 0, 0, 0), None),
    ("orthoglide_3puu.yaml", (10, -20, 30), "wrench", (100, -50, 20, 1000, 0, 0), 3),
    ("serial_arm.yaml", (700, 100, 350), "wrench", (0, 0, -200, 0, 0, 0), None),
    ("orthoglide_3puu_links.yaml", (0, 0, 0), "displacement", (0.2, 0, 0, 0, 0, 0), None),
])
def test_loaded_save_is_the_cli_output(tmp_path, name, at, mode, values, steps):
    extra = [f"--{mode}", *values] + ([] if steps is None else ["--steps", steps])
    cli = cli_text(EXAMPLES / name, at, (0, 0, 0), *extra)
    options = {mode: list(values)} | ({} if steps is None else {"steps": steps})
    _, result, loaded = library(EXAMPLES / name, at, **options)
    text = result.save(tmp_path / "both.json", loaded=loaded).read_text(encoding="utf-8")
    assert text == cli
    assert json.loads(text) == result.to_dict(loaded=loaded)
    doc = json.loads(loaded.save(tmp_path / "loaded.json").read_text(encoding="utf-8"))
    assert doc == loaded.to_dict() == json.loads(cli)["loaded"]
    assert ("curve" in doc) == (mode == "wrench")
    assert ("link_segments" in doc) == name.endswith("_links.yaml")


# -- batches -----------------------------------------------------------------------------------------
def close(a, b, path="doc"):
    """Two JSON documents equal: the same keys, strings, booleans and integers, numbers to 1e-9
    of their matrix's or vector's largest entry (a batch and a single posture take the same
    kernels; the IK's and solvers' tolerances bound what differs)."""
    assert type(a) is type(b), path
    if isinstance(a, dict):
        assert a.keys() == b.keys(), path
        for k in a:
            close(a[k], b[k], f"{path}.{k}")
    elif isinstance(a, list) and a and all(isinstance(x, (int, float, list)) for x in a) \
            and not any(isinstance(x, (bool, dict)) for x in a):
        x, y = np.array(a, dtype=float), np.array(b, dtype=float)
        assert x.shape == y.shape, path
        scale = max(np.abs(x).max(), np.abs(y).max(), 1e-300)
        assert np.allclose(x, y, rtol=0, atol=1e-9 * scale), path
    elif isinstance(a, list):
        assert len(a) == len(b), path
        for i, (x, y) in enumerate(zip(a, b)):
            close(x, y, f"{path}[{i}]")
    elif isinstance(a, float):
        assert a == pytest.approx(b, rel=1e-9, abs=1e-9), path
    else:
        assert a == b, path


POINTS = np.array([[[0.0, 0, 0], [10, -20, 30], [-40, 5, 12]],
                   [[25, 25, 25], [-10, 0, 60], [3, 3, -3]]])   # a (2, 3) batch, mm


def test_batch_document_is_the_single_posture_documents(puu, tmp_path):
    posture = puu.posture(POINTS)
    result = puu.stiffness(posture)
    dt = [0.5, 0.5, 0.5, 0, 0, 0]
    loaded = puu.loaded(posture, displacement=dt)
    doc = result.to_dict(loaded=loaded)
    assert set(doc) == {"batch_shape", "postures"} and doc["batch_shape"] == [2, 3]
    assert len(doc["postures"]) == 6
    for i, p in enumerate(POINTS.reshape(-1, 3)):                 # flat (C) order
        one = puu.posture(p)
        single = puu.stiffness(one).to_dict(loaded=puu.loaded(one, displacement=dt))
        close(doc["postures"][i], single, f"postures[{i}]")
        assert doc["postures"][i]["pose"]["position"] == p.tolist()
    ld = loaded.to_dict()
    assert ld["batch_shape"] == [2, 3]
    assert ld["postures"] == [d["loaded"] for d in doc["postures"]]
    assert json.loads(result.save(tmp_path / "batch.json", loaded=loaded)
                      .read_text(encoding="utf-8")) == doc


def test_batch_with_a_singular_posture(hinge):
    robot = pkmstiff.load(hinge)
    result = robot.stiffness(robot.posture([[100.0, 0, 0], [100.0, 0, 0]]))
    doc = result.to_dict()
    assert [d["compliance"] for d in doc["postures"]] == [None, None]
    assert [d["rank"] for d in doc["postures"]] == [5, 5]


def test_loaded_batch_compliance_where_one_posture_is_singular(puu):
    """A loaded batch whose K^F is singular at one posture: that one's compliance is None, the
    others' the same numbers as the batch's own compliance where it is regular."""
    from pkmstiff._util.resultjson import loaded_compliances

    loaded = puu.loaded(puu.posture(POINTS[0]), displacement=[0.5, 0.5, 0.5, 0, 0, 0])
    K = loaded.stiffness.copy()
    K[1] = np.diag([1.0, 1.0, 1.0, 1.0, 1.0, 0.0])
    import dataclasses

    broken = dataclasses.replace(loaded, stiffness=K)
    C = loaded_compliances(broken)
    assert C[1] is None
    for i in (0, 2):
        assert np.array_equal(C[i], loaded.compliance[i])
    assert [d["compliance"] is None for d in broken.to_dict()["postures"]] == [False, True, False]


def test_empty_batch(puu):
    posture = puu.posture(np.zeros((0, 3)))
    assert puu.stiffness(posture).to_dict() == {"batch_shape": [0], "postures": []}


# -- errors ------------------------------------------------------------------------------------------
def test_errors(puu, tmp_path):
    posture = puu.posture([0.0, 0, 0])
    result = puu.stiffness(posture)
    by_hand = StiffnessResult(result.stiffness, result.rank, result.singular, {}, result.chains,
                              (), result._compliance)
    with pytest.raises(InputError, match="carries no posture"):
        by_hand.to_dict()
    other = puu.loaded(puu.posture([[0.0, 0, 0]]), displacement=[0.5, 0, 0, 0, 0, 0])
    with pytest.raises(InputError, match=r"batch shape \(1,\) is not the stiffness result's \(\)"):
        result.to_dict(loaded=other)
    with pytest.raises(PkmstiffError, match="cannot write .*no_such_dir"):
        result.save(tmp_path / "no_such_dir" / "r.json")
    with pytest.raises(PkmstiffError, match="cannot write"):
        other.save(tmp_path)                                       # a directory


# -- the documented keys -----------------------------------------------------------------------------
def key_paths(doc, prefix=""):
    """Every key of a document as the docs write it: ``chains[i].name``, ``loaded.curve``."""
    for k, v in doc.items():
        path = f"{prefix}{k}"
        yield path
        if isinstance(v, dict) and k not in ("units", "pose", "link_segments"):
            yield from key_paths(v, path + ".")
        elif isinstance(v, list) and v and isinstance(v[0], dict) and k != "curve":
            yield from key_paths(v[0], path + "[i].")


def test_every_key_is_documented():
    text = (ROOT / "docs" / "json-output.md").read_text(encoding="utf-8")
    documented = set(re.findall(r"^\| `([^`]+)` \|", text, re.M))
    _, result, loaded = library(EXAMPLES / "orthoglide_3puu_links.yaml", (0, 0, 0),
                                wrench=[100.0, 0, 0, 0, 0, 0])
    paths = set(key_paths(result.to_dict(loaded=loaded)))
    # an object or list key is documented by its own row or by its members' rows
    undocumented = {p for p in paths if p not in documented
                    and not any(d.startswith(p + ".") or d.startswith(p + "[i].")
                                for d in documented)}
    assert undocumented == set()
    assert {"pose", "loaded", "loaded.chains"} <= paths
    batch = pkmstiff.load(EXAMPLES / "orthoglide_3puu.yaml")
    doc = batch.stiffness(batch.posture(POINTS)).to_dict()
    assert set(doc) <= documented                                  # batch_shape, postures
