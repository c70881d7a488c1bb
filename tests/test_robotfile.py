"""The robot file reader (format pkmstiff/1): bad input gives one clear message naming the place,
good input builds the model the file describes.

Every test writes a small file under ``tmp_path`` (a mutation of ``BASE_YAML``) and reads it with
:func:`pkmstiff.load`, so the file path is part of every message checked. Expected values are derived
by hand (closed forms, exact inverses), never copied from the library's output.
"""

from __future__ import annotations

import math
import re
import textwrap

import numpy as np
import pytest
import yaml

import pkmstiff
from pkmstiff import ChainRigidityError, ModelError, PkmstiffError, RobotFileError
from pkmstiff.links import sections
from pkmstiff.links.beams import euler_bernoulli_compliance
from pkmstiff.robotfile import parse_transform

# A small valid robot: one chain (actuator, foot spring, U joint, beam link, U joint).
# Element indices: 0 actuator, 1 fixed, 2 spring joint, 3 passive, 4 fixed, 5 spring link, 6 passive.
BASE_YAML = textwrap.dedent("""\
    format: pkmstiff/1
    name: test arm
    units: {length: mm, force: N}
    materials:
      steel: {E: 210000, nu: 0.3}
    springs:
      joint:
        stiffness:
          - [1000, 0, 0, 0, 0, 0]
          - [0, 2000, 0, 0, 0, 0]
          - [0, 0, 3000, 0, 0, 0]
          - [0, 0, 0, 4.0e+6, 0, 0]
          - [0, 0, 0, 0, 5.0e+6, 0]
          - [0, 0, 0, 0, 0, 6.0e+6]
      link:
        beam: {length: 200, material: steel, section: {circle: {diameter: 12}}}
    chains:
      - name: left
        base: [{ty: 50}]
        elements:
          - actuator: tx
            stiffness: 2000
          - fixed: {tx: 100}
          - spring: joint
          - passive: [rz, ry]
          - fixed: {tx: 200}
          - spring: link
          - passive: [ry, rz]
        tool: {tx: 10}
    """)


def base() -> dict:
    """A fresh copy of the base document, to mutate."""
    return yaml.safe_load(BASE_YAML)


def write(tmp_path, doc, name="robot.yaml"):
    path = tmp_path / name
    path.write_text(doc if isinstance(doc, str) else yaml.safe_dump(doc, sort_keys=False),
                    encoding="utf-8")
    return path


def load(tmp_path, doc):
    return pkmstiff.load(write(tmp_path, doc))


def elements(doc, chain=0):
    return doc["chains"][chain]["elements"]


def bad(tmp_path, doc, match, *, chain=None, element=None, key=None, exc=RobotFileError):
    """Load ``doc``; assert the error type, that the message matches ``match`` and that it names the
    file and the given chain, element index and key (both as attributes and in the text)."""
    path = write(tmp_path, doc)
    with pytest.raises(exc, match=match) as info:
        pkmstiff.load(path)
    err = info.value
    text = str(err)
    assert text.startswith(str(path)), text
    assert err.file == str(path)
    if chain is not None:
        assert err.chain == chain and f"chain {chain!r}" in text, text
    if element is not None:
        assert err.element == element and f"element {element}" in text, text
    if key is not None:
        assert err.key == key and f"key {key!r}" in text, text
    assert "\n" not in text  # one line
    return err


def spring_block(robot, name, chain=0):
    return next(s for s in robot.chains[chain].springs if s.name == name)


def test_base_document_is_valid(tmp_path):
    robot = load(tmp_path, base())
    assert robot.name == "test arm"
    assert robot.units == {"length": "mm", "force": "N"}
    assert [c.name for c in robot.chains] == ["left"]
    chain = robot.chains[0]
    # actuator (q, theta), 6 + 6 spring coordinates, 4 passive joints
    assert chain.n_vars == 2 + 6 + 2 + 6 + 2
    assert len(chain.actuated) == 1 and len(chain.passive) == 4 and len(chain.theta) == 13
    assert [e.kind for e in chain.elements] == ["actuator", "fixed", "spring", "passive", "fixed",
                                                "spring", "passive"]
    assert robot.source == str(tmp_path / "robot.yaml")


# -- reading the file ---------------------------------------------------------------------------
def test_missing_file(tmp_path):
    path = tmp_path / "nope.yaml"
    with pytest.raises(RobotFileError, match="cannot read robot file: No such file") as info:
        pkmstiff.load(path)
    assert str(info.value).startswith(str(path))


def test_directory_instead_of_file(tmp_path):
    with pytest.raises(RobotFileError, match="cannot read robot file"):
        pkmstiff.load(tmp_path)


def test_not_utf8_text(tmp_path):
    path = tmp_path / "binary.yaml"
    path.write_bytes(b"\xff\xfe\x00format")
    with pytest.raises(RobotFileError, match="not UTF-8 text"):
        pkmstiff.load(path)


def test_invalid_yaml_names_line(tmp_path):
    text = BASE_YAML.replace("  - name: left\n", "  - name: left\n    base: [{ty: 50}\n", 1)
    lines = text.splitlines()
    broken = next(i for i, line in enumerate(lines) if line == "    base: [{ty: 50}") + 1
    err = bad(tmp_path, text, r"invalid YAML at line \d+, column \d+")
    line = int(re.search(r"line (\d+)", str(err)).group(1))
    assert broken <= line <= broken + 2  # the parser notices at the next line


def test_invalid_yaml_exact_line(tmp_path):
    bad(tmp_path, "format: pkmstiff/1\nname: x\nchains: : oops\n", "invalid YAML at line 3, column")


def test_empty_file(tmp_path):
    bad(tmp_path, "", "the file is empty; a robot file starts with 'format: pkmstiff/1'")


def test_top_level_not_a_mapping(tmp_path):
    bad(tmp_path, "- 1\n- 2\n", "the robot file must be a mapping")


def test_duplicate_yaml_key_is_rejected(tmp_path):
    # plain YAML keeps the last of two equal keys; silently losing a spring would be worse
    text = BASE_YAML.replace("  link:\n", "  joint: {compliance: 1}\n  link:\n", 1)
    line = text.splitlines().index("  joint: {compliance: 1}") + 1
    bad(tmp_path, text, rf"invalid YAML at line {line}, column \d+: key 'joint' appears twice "
                        rf"\(first at line \d+\)")


def test_python_tags_are_not_executed(tmp_path):
    marker = tmp_path / "executed"
    text = BASE_YAML.replace(
        "name: test arm", f"name: !!python/object/apply:os.system ['touch {marker}']")
    bad(tmp_path, text, "invalid YAML at line 2, column 7: could not determine a constructor "
                        "for the tag 'tag:yaml.org,2002:python/object/apply:os.system'")
    assert not marker.exists()
    text = BASE_YAML.replace("name: test arm", "name: !!python/object:collections.OrderedDict {}")
    bad(tmp_path, text, "invalid YAML at line 2.*python/object")


# -- format, unknown keys -----------------------------------------------------------------------
def test_missing_format(tmp_path):
    doc = base()
    del doc["format"]
    bad(tmp_path, doc, "missing; a robot file starts with 'format: pkmstiff/1'", key="format")


def test_wrong_format(tmp_path):
    doc = base()
    doc["format"] = "pkmstiff/2"
    bad(tmp_path, doc, "expected format: pkmstiff/1, got 'pkmstiff/2'", key="format")


def test_unknown_top_level_key_suggests_close_name(tmp_path):
    doc = base()
    doc["spring"] = {}
    bad(tmp_path, doc, r"unknown key 'spring' \(did you mean 'springs'\?\) in the robot file; "
                       r"allowed keys: chains, description, format, materials, name, payload, springs, units",
        key="spring")


def test_unknown_chain_key(tmp_path):
    doc = base()
    doc["chains"][0]["tools"] = []
    bad(tmp_path, doc, r"unknown key 'tools' \(did you mean 'tool'\?\) in a chain; allowed keys: "
                       "base, elements, name, tool", chain="left", key="tools")


def test_unknown_element_key(tmp_path):
    doc = base()
    elements(doc)[0]["stifness"] = 1.0
    bad(tmp_path, doc, r"unknown key 'stifness' \(did you mean 'stiffness'\?\) in actuator element",
        chain="left", element=0, key="stifness")
    doc = base()
    elements(doc)[1]["initial"] = 0.0
    bad(tmp_path, doc, "unknown key 'initial' in fixed element; allowed keys: fixed",
        chain="left", element=1, key="initial")


def test_unknown_material_key(tmp_path):
    doc = base()
    doc["materials"]["steel"]["rho"] = 7.8e-9
    bad(tmp_path, doc, "unknown key 'rho' in material 'steel'; allowed keys: E, G, nu",
        key="materials.steel.rho")


def test_unknown_spring_key(tmp_path):
    doc = base()
    doc["springs"]["joint"]["damping"] = 1.0
    bad(tmp_path, doc, "unknown key 'damping' in spring 'joint'; allowed keys: beam, compliance, "
                       "file, multibeam, scale, stiffness", key="springs.joint.damping")


def test_unknown_beam_key(tmp_path):
    doc = base()
    doc["springs"]["link"]["beam"]["lenght"] = 1.0
    bad(tmp_path, doc, r"unknown key 'lenght' \(did you mean 'length'\?\) in beam",
        key="springs.link.beam.lenght")


def test_unknown_section_key_and_kind(tmp_path):
    doc = base()
    doc["springs"]["link"]["beam"]["section"] = {"circle": {"radius": 6}}
    bad(tmp_path, doc, "unknown key 'radius' in section circle; allowed keys: diameter",
        key="springs.link.beam.section.circle.radius")
    doc["springs"]["link"]["beam"]["section"] = {"hexagon": {"width": 6}}
    bad(tmp_path, doc, "unknown section 'hexagon'; expected one of circle, tube, rectangle, rectangular_tube, i_section, custom",
        key="springs.link.beam.section.hexagon")


def test_unknown_units_key(tmp_path):
    doc = base()
    doc["units"]["time"] = "s"
    bad(tmp_path, doc, "unknown key 'time' in units", key="units.time")


def test_several_unknown_keys_are_all_named(tmp_path):
    doc = base()
    doc["chains"][0].update(colour="red", elemnts=[])
    bad(tmp_path, doc, r"unknown keys 'colour', 'elemnts' \(did you mean 'elements'\?\) in a chain",
        chain="left", key="colour")


# -- axes, references ---------------------------------------------------------------------------
AXES_MSG = "expected one of tx, ty, tz, rx, ry, rz"


def test_unknown_actuator_axis(tmp_path):
    doc = base()
    elements(doc)[0]["actuator"] = "x"
    bad(tmp_path, doc, f"unknown axis 'x'; {AXES_MSG}", chain="left", element=0, key="actuator")


def test_unknown_passive_axis(tmp_path):
    doc = base()
    elements(doc)[3]["passive"] = ["rz", "rw"]
    bad(tmp_path, doc, f"unknown axis 'rw'; {AXES_MSG}", chain="left", element=3, key="passive")
    elements(doc)[3]["passive"] = "Rz"
    bad(tmp_path, doc, f"unknown axis 'Rz'; {AXES_MSG}", chain="left", element=3, key="passive")


def test_empty_passive_list(tmp_path):
    doc = base()
    elements(doc)[3]["passive"] = []
    bad(tmp_path, doc, "passive needs at least one axis", chain="left", element=3, key="passive")


def test_unknown_spring1_axis(tmp_path):
    doc = base()
    elements(doc).append({"spring1": "yaw", "stiffness": 10.0})
    bad(tmp_path, doc, f"unknown axis 'yaw'; {AXES_MSG}", chain="left", element=7, key="spring1")


def test_unknown_transform_axis(tmp_path):
    doc = base()
    elements(doc)[4]["fixed"] = {"x": 200}
    bad(tmp_path, doc, f"unknown transform 'x'; {AXES_MSG} or matrix", chain="left", element=4,
        key="fixed")
    doc = base()
    doc["chains"][0]["base"] = [{"ty": 50}, {"rot": 1.0}]
    bad(tmp_path, doc, "unknown transform 'rot'", chain="left", key="base[1]")
    doc = base()
    doc["chains"][0]["tool"] = {"tw": 1.0}
    bad(tmp_path, doc, "unknown transform 'tw'", chain="left", key="tool")


def test_transform_with_two_ops_in_one_mapping(tmp_path):
    doc = base()
    elements(doc)[1]["fixed"] = {"tx": 100, "rz": 0.1}
    bad(tmp_path, doc, r"a transform is one mapping like \{tx: 10.0\}.*or a list of them applied "
                       "left to right", chain="left", element=1, key="fixed")


def test_unknown_spring_name(tmp_path):
    doc = base()
    elements(doc)[5]["spring"] = "lnk"
    bad(tmp_path, doc, "unknown spring 'lnk'; defined springs: joint, link", chain="left",
        element=5, key="spring")


def test_unknown_spring_name_without_springs(tmp_path):
    doc = base()
    del doc["springs"]
    bad(tmp_path, doc, r"unknown spring 'joint'; defined springs: \(none\)", chain="left",
        element=2, key="spring")


def test_missing_material_in_beam(tmp_path):
    doc = base()
    doc["springs"]["link"]["beam"]["material"] = "aluminium"
    bad(tmp_path, doc, "unknown material 'aluminium'; defined materials: steel",
        key="springs.link.beam.material")
    del doc["springs"]["link"]["beam"]["material"]
    bad(tmp_path, doc, "beam needs length, material and section; missing material",
        key="springs.link.beam")


def test_beam_without_any_materials(tmp_path):
    doc = base()
    del doc["materials"]
    bad(tmp_path, doc, r"unknown material 'steel'; defined materials: \(none\)",
        key="springs.link.beam.material")


def test_bad_beam_values(tmp_path):
    doc = base()
    doc["springs"]["link"]["beam"]["length"] = 0
    bad(tmp_path, doc, "must be positive, got 0.0", key="springs.link.beam.length")
    doc = base()
    doc["springs"]["link"]["beam"]["section"] = {"tube": {"outer": 10, "inner": 12}}
    bad(tmp_path, doc, "inner diameter must satisfy 0 <= inner < outer",
        key="springs.link.beam.section.tube")
    doc["springs"]["link"]["beam"]["section"] = {"tube": {"outer": 10}}
    bad(tmp_path, doc, "section tube needs outer, inner; missing inner",
        key="springs.link.beam.section.tube")
    doc["springs"]["link"]["beam"]["section"] = {"circle": {"diameter": -3}}
    bad(tmp_path, doc, "diameter must be a positive number", key="springs.link.beam.section.circle")
    doc["springs"]["link"]["beam"]["section"] = {"circle": {"diameter": 3}, "tube": {}}
    bad(tmp_path, doc, "section must be one of circle, tube, rectangle, rectangular_tube, i_section, custom",
        key="springs.link.beam.section")


# -- matrices -----------------------------------------------------------------------------------
def diag6(*values):
    M = np.diag(np.array(values, dtype=float))
    return M.tolist()


def test_non_symmetric_stiffness(tmp_path):
    doc = base()
    M = np.diag([1000.0, 2000, 3000, 4e6, 5e6, 6e6])
    M[1, 5] = 100.0
    doc["springs"]["joint"]["stiffness"] = M.tolist()
    bad(tmp_path, doc, r"stiffness matrix must be symmetric; element \[1\]\[5\] = 100 but "
                       r"\[5\]\[1\] = 0", key="springs.joint.stiffness")


def test_non_symmetric_compliance(tmp_path):
    doc = base()
    M = np.diag([1e-3, 1e-3, 1e-3, 1e-6, 1e-6, 1e-6])
    M[3, 0] = 1e-5
    doc["springs"]["joint"] = {"compliance": M.tolist()}
    bad(tmp_path, doc, r"compliance matrix must be symmetric; element \[0\]\[3\] = 0 but \[3\]\[0\] = 1e-05",
        key="springs.joint.compliance")


def test_not_positive_definite_stiffness(tmp_path):
    doc = base()
    M = np.diag([1000.0, 1000, 1000, 1e6, 1e6, 1e6])
    M[0, 1] = M[1, 0] = 2000.0  # symmetric, positive diagonal, eigenvalue -1000
    doc["springs"]["joint"]["stiffness"] = M.tolist()
    bad(tmp_path, doc, "stiffness matrix must be positive definite; its smallest eigenvalue",
        key="springs.joint.stiffness")


def test_not_positive_definite_compliance(tmp_path):
    doc = base()
    doc["springs"]["joint"] = {"compliance": diag6(1e-3, 1e-3, 0.0, 1e-6, 1e-6, 1e-6)}
    bad(tmp_path, doc, "compliance matrix must be positive definite; its diagonal has "
                       "non-positive entries", key="springs.joint.compliance")


def test_singular_stiffness(tmp_path):
    doc = base()
    M = np.diag([1000.0, 1000, 1000, 1e6, 1e6, 1e6])
    M[0, 1] = M[1, 0] = 1000.0  # rank 5
    doc["springs"]["joint"]["stiffness"] = M.tolist()
    bad(tmp_path, doc, "must be positive definite", key="springs.joint.stiffness")


@pytest.mark.parametrize("value, got", [
    (np.eye(5).tolist(), r"got 5 rows of lengths \[5, 5, 5, 5, 5\]"),
    (np.eye(6).tolist()[:5] + [[1, 0, 0, 0, 0]], r"got 6 rows of lengths \[6, 6, 6, 6, 6, 5\]"),
    ([1, 2, 3, 4, 5, 6], r"got a list of 6 items that are not all rows \(lists of numbers\)"),
    (1000.0, "got float"),
])
def test_wrong_stiffness_shape(tmp_path, value, got):
    doc = base()
    doc["springs"]["joint"]["stiffness"] = value
    bad(tmp_path, doc, r"expected a 6x6 matrix \(list of 6 rows of 6 numbers\), " + got,
        key="springs.joint.stiffness")


def test_wrong_transform_matrix_shape(tmp_path):
    doc = base()
    elements(doc)[1]["fixed"] = {"matrix": np.eye(3).tolist()}
    bad(tmp_path, doc, r"expected a 4x4 matrix \(list of 4 rows of 4 numbers\), got 3 rows",
        chain="left", element=1, key="fixed")


def test_spring_needs_exactly_one_definition(tmp_path):
    doc = base()
    doc["springs"]["joint"]["compliance"] = diag6(1, 1, 1, 1, 1, 1)
    bad(tmp_path, doc, "a spring is given by exactly one of stiffness, compliance, beam, multibeam, file",
        key="springs.joint")
    doc["springs"]["joint"] = {}
    bad(tmp_path, doc, "a spring is given by exactly one of", key="springs.joint")


# -- scalars ------------------------------------------------------------------------------------
def test_non_numeric_values(tmp_path):
    doc = base()
    elements(doc)[0]["stiffness"] = "stiff"
    bad(tmp_path, doc, "expected a number, got 'stiff'", chain="left", element=0, key="stiffness")
    doc = base()
    M = diag6(1000, 2000, 3000, 4e6, 5e6, 6e6)
    M[2][2] = "a lot"
    doc["springs"]["joint"]["stiffness"] = M
    bad(tmp_path, doc, "expected a number, got 'a lot'", key="springs.joint.stiffness")
    doc = base()
    doc["materials"]["steel"]["E"] = [210000]
    bad(tmp_path, doc, r"expected a number, got \[210000\]", key="materials.steel.E")
    doc = base()
    elements(doc)[0]["stiffness"] = True  # YAML 'yes'/'true' is not a number
    bad(tmp_path, doc, "expected a number, got True", chain="left", element=0, key="stiffness")
    doc = base()
    elements(doc)[4]["fixed"] = {"tx": ".nan"}
    bad(tmp_path, doc, "expected a number, got '.nan'", chain="left", element=4)
    doc = base()
    elements(doc)[4]["fixed"] = {"tx": float("inf")}
    bad(tmp_path, doc, "expected a finite number, got inf", chain="left", element=4)


def test_non_positive_stiffness(tmp_path):
    doc = base()
    elements(doc)[0]["stiffness"] = -5
    bad(tmp_path, doc, "must be positive, got -5.0", chain="left", element=0, key="stiffness")


def test_missing_actuator_stiffness(tmp_path):
    doc = base()
    del elements(doc)[0]["stiffness"]
    bad(tmp_path, doc, "actuator element needs 'stiffness'", chain="left", element=0,
        key="stiffness")


def test_scientific_notation_without_dot_is_a_number(tmp_path):
    # YAML 1.1 (PyYAML) reads 2.1e5 and 7e4 as strings; the reader accepts them as numbers
    text = BASE_YAML.replace("{E: 210000, nu: 0.3}", "{E: 2.1e5, nu: 3e-1}")
    assert yaml.safe_load(text)["materials"]["steel"]["E"] == "2.1e5"
    a, b = load(tmp_path, text), load(tmp_path, base())
    np.testing.assert_array_equal(spring_block(a, "link").stiffness,
                                  spring_block(b, "link").stiffness)


@pytest.mark.parametrize("angle", ["90 degrees", "ninety", "pi/2", "90d", "90°"])
def test_bad_angle_strings(tmp_path, angle):
    doc = base()
    elements(doc)[1]["fixed"] = [{"tx": 100}, {"rz": angle}]
    bad(tmp_path, doc, re.escape(f"cannot read angle {angle!r}; write a number in rad or e.g. "
                                 "'90deg'"), chain="left", element=1, key="fixed[1]")


def test_angle_string_on_a_length(tmp_path):
    doc = base()
    elements(doc)[1]["fixed"] = {"tx": "90deg"}
    bad(tmp_path, doc, "expected a number, got '90deg'", chain="left", element=1, key="fixed")


def test_angle_strings_equal_radians():
    # cos/sin of pi/2 (6e-17) and exact 0/1: atol 1e-15 = 4.5 EPS; the parsed angles differ from
    # the radians by at most an ulp (deg -> rad is one product), whose sin/cos differ by ~ EPS
    np.testing.assert_allclose(parse_transform({"rz": "90deg"}),
                               [[0, -1, 0, 0], [1, 0, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1]],
                               atol=1e-15)
    for text, value in [("90deg", math.pi / 2), ("-45 deg", -math.pi / 4), ("1.5rad", 1.5),
                        ("1.5", 1.5), ("1e1deg", math.pi / 18), (".5rad", 0.5)]:
        np.testing.assert_allclose(parse_transform({"ry": text}),
                                   parse_transform({"ry": value}), rtol=0, atol=1e-15)


def test_angle_strings_in_a_file(tmp_path):
    doc = base()
    elements(doc)[1]["fixed"] = [{"tx": 100}, {"rz": "90deg"}, {"rz": "-90deg"}]
    doc["chains"][0]["base"] = [{"ty": 50}, {"rx": "180deg"}]
    a = load(tmp_path, doc)
    doc["chains"][0]["base"] = [{"ty": 50}, {"rx": math.pi}]
    b = load(tmp_path, doc)
    # rotations by pi/2 and pi (cos = -1, sin = 1.2e-16), products with the exact translation 50:
    # a few ulps of O(1) entries (the 50 only multiplies exact zeros or ones)
    np.testing.assert_allclose(a.chains[0].constants, b.chains[0].constants, atol=1e-15)
    np.testing.assert_allclose(a.chains[0].constants[0],
                               [[1, 0, 0, 0], [0, -1, 0, 50], [0, 0, -1, 0], [0, 0, 0, 1]],
                               atol=1e-15)


# -- materials ----------------------------------------------------------------------------------
@pytest.mark.parametrize("nu", [0.5, 0.7, -1.0, -2.0])
def test_poisson_ratio_out_of_range(tmp_path, nu):
    doc = base()
    doc["materials"]["steel"]["nu"] = nu
    bad(tmp_path, doc, re.escape(f"Poisson's ratio must lie in (-1, 0.5), got {float(nu)}"),
        key="materials.steel.nu")


def test_material_needs_exactly_one_of_g_and_nu(tmp_path):
    doc = base()
    doc["materials"]["steel"]["G"] = 80000
    bad(tmp_path, doc, r"give exactly one of G \(shear modulus\) or nu \(Poisson's ratio\)",
        key="materials.steel")
    doc["materials"]["steel"] = {"E": 210000}
    bad(tmp_path, doc, "give exactly one of G", key="materials.steel")
    doc["materials"]["steel"] = {"G": 80000}
    bad(tmp_path, doc, "material needs Young's modulus E and one of G or nu", key="materials.steel")
    doc["materials"]["steel"] = {"E": -1, "G": 80000}
    bad(tmp_path, doc, "must be positive", key="materials.steel.E")


def test_material_with_nu_gives_shear_modulus(tmp_path):
    # G = E / (2 (1 + nu)): E = 200000, nu = 0.25 -> G = 80000 exactly; torsion stiffness G J / L
    d, L = 12.0, 200.0
    J = math.pi * d**4 / 32
    doc = base()
    doc["materials"]["steel"] = {"E": 200000, "nu": 0.25}
    K_nu = spring_block(load(tmp_path, doc), "link").stiffness
    # the torsion term is decoupled (a 1x1 block of the inverse): a few ulps; rel 1e-12 = 4500 EPS
    assert K_nu[3, 3] == pytest.approx(80000 * J / L, rel=1e-12)
    doc["materials"]["steel"] = {"E": 200000, "G": 80000}
    K_g = spring_block(load(tmp_path, doc), "link").stiffness
    np.testing.assert_allclose(K_nu, K_g, rtol=1e-12, atol=0)


# -- springs ------------------------------------------------------------------------------------
def test_compliance_gives_the_inverse(tmp_path):
    # block-diagonal with an exact inverse: [[2, 1], [1, 1]]^-1 = [[1, -1], [-1, 2]]
    K = np.zeros((6, 6))
    C = np.zeros((6, 6))
    K[np.ix_([0, 4], [0, 4])] = [[2000.0, 1000.0], [1000.0, 1000.0]]
    C[np.ix_([0, 4], [0, 4])] = [[1e-3, -1e-3], [-1e-3, 2e-3]]
    for i, k in zip((1, 2, 3, 5), (2000.0, 4000.0, 5e6, 8e6)):
        K[i, i], C[i, i] = k, 1.0 / k
    doc = base()
    doc["springs"]["joint"] = {"compliance": C.tolist()}
    K_from_c = spring_block(load(tmp_path, doc), "joint").stiffness
    # 1x1 and 2x2 blocks (cond 6.9) inverted from decimal inputs (1e-3 is not exact in binary):
    # a few ulps of each entry, rtol 1e-12; atol 1e-9 for the exact zeros (entries up to 8e6)
    np.testing.assert_allclose(K_from_c, K, rtol=1e-12, atol=1e-9)
    doc["springs"]["joint"] = {"stiffness": K.tolist()}
    np.testing.assert_array_equal(spring_block(load(tmp_path, doc), "joint").stiffness, K)


def test_beam_spring_is_inverse_of_euler_bernoulli_compliance(tmp_path):
    E, nu, d, L = 210000.0, 0.3, 12.0, 200.0
    G = E / (2 * (1 + nu))
    K = spring_block(load(tmp_path, base()), "link").stiffness
    C = euler_bernoulli_compliance(L, E, G, sections.circle(d))
    # K C - I for the 2x2 bending blocks diag(L, 1) M diag(L, 1) with cond(M) ~ 15: the inverse
    # is componentwise accurate to ~ 100 EPS (scaling does not change LU's pivots), so the
    # residual is ~ 1e-14 (measured 5.7e-14 at most); atol 1e-9 is loose, rel 1e-12 below = 4500
    # EPS for the entries themselves (measured 9e-16)
    np.testing.assert_allclose(K @ C, np.eye(6), atol=1e-9)
    # and the classic cantilever stiffness, by hand: A = pi d^2/4, I = pi d^4/64, J = 2 I
    A, I = math.pi * d**2 / 4, math.pi * d**4 / 64
    assert K[0, 0] == pytest.approx(E * A / L, rel=1e-12)
    assert K[3, 3] == pytest.approx(G * 2 * I / L, rel=1e-12)
    for t, r, sign in ((1, 5, -1), (2, 4, +1)):  # (ty, rz) and (tz, ry) bending blocks
        assert K[t, t] == pytest.approx(12 * E * I / L**3, rel=1e-12)
        assert K[r, r] == pytest.approx(4 * E * I / L, rel=1e-12)
        assert K[t, r] == pytest.approx(sign * 6 * E * I / L**2, rel=1e-12)


def test_rectangle_torsion_constant_hand_value():
    # a = 40, b = 30: J = 40 * 30^3 * (1/3 - 0.21 * 0.75 * (1 - 0.75^4 / 12)) = 194385.05859375
    # (a scalar formula: a few ulps; rel 1e-13 allows the one digit the 1/3 - ... difference loses)
    hand = 194385.05859375
    assert sections.rectangle_torsion_constant(40.0, 30.0) == pytest.approx(hand, rel=1e-13)
    assert sections.rectangle_torsion_constant(30.0, 40.0) == pytest.approx(hand, rel=1e-13)
    assert sections.rectangle(width=40.0, height=30.0).J == pytest.approx(hand, rel=1e-13)
    assert sections.rectangle(width=30.0, height=40.0).J == pytest.approx(hand, rel=1e-13)
    # square a = b = 10: J = 10^4 (1/3 - 0.21 (1 - 1/12)) = 1408.3333...
    assert sections.rectangle_torsion_constant(10.0, 10.0) == pytest.approx(
        1e4 * (1 / 3 - 0.21 * 11 / 12), rel=1e-13)


def test_rectangle_beam_orientation(tmp_path):
    # width along local y, height along local z: Iz = h w^3/12 (bending in x-y), Iy = w h^3/12
    w, h, L, E, G = 40.0, 30.0, 80.0, 70000.0, 26000.0
    doc = base()
    doc["materials"] = {"al": {"E": E, "G": G}}
    doc["springs"]["link"]["beam"] = {"length": L, "material": "al",
                                      "section": {"rectangle": {"width": w, "height": h}}}
    K = spring_block(load(tmp_path, doc), "link").stiffness
    # entries of the inverse of a block-diagonal compliance, each block componentwise accurate
    # to ~ 100 EPS (see the circle above): rel 1e-12 (measured 9e-16)
    Iz, Iy = 160000.0, 90000.0  # 30 * 40^3 / 12, 40 * 30^3 / 12
    assert K[0, 0] == pytest.approx(E * w * h / L, rel=1e-12)
    assert K[1, 1] == pytest.approx(12 * E * Iz / L**3, rel=1e-12)
    assert K[2, 2] == pytest.approx(12 * E * Iy / L**3, rel=1e-12)
    assert K[3, 3] == pytest.approx(G * 194385.05859375 / L, rel=1e-12)
    assert K[4, 4] == pytest.approx(4 * E * Iy / L, rel=1e-12)
    assert K[5, 5] == pytest.approx(4 * E * Iz / L, rel=1e-12)


def test_custom_and_tube_sections(tmp_path):
    E, G, L = 70000.0, 26000.0, 100.0
    doc = base()
    doc["materials"] = {"al": {"E": E, "G": G}}
    doc["springs"]["link"]["beam"] = {"length": L, "material": "al", "section": {
        "custom": {"A": 50.0, "Iy": 300.0, "Iz": 400.0, "J": 500.0}}}
    K = spring_block(load(tmp_path, doc), "link").stiffness
    # as for the rectangle: the inverse's blocks to ~ 100 EPS, rtol 1e-12 (measured 3e-16)
    np.testing.assert_allclose(np.diag(K), [E * 50 / L, 12 * E * 400 / L**3, 12 * E * 300 / L**3,
                                            G * 500 / L, 4 * E * 300 / L, 4 * E * 400 / L],
                               rtol=1e-12)
    doc["springs"]["link"]["beam"]["section"] = {"tube": {"outer": 20.0, "inner": 16.0}}
    K = spring_block(load(tmp_path, doc), "link").stiffness
    A = math.pi * (20**2 - 16**2) / 4
    J = math.pi * (20**4 - 16**4) / 32
    assert K[0, 0] == pytest.approx(E * A / L, rel=1e-12)
    assert K[3, 3] == pytest.approx(G * J / L, rel=1e-12)


# -- transforms ---------------------------------------------------------------------------------
def test_matrix_equals_list_of_ops(tmp_path):
    # [{tx: 100}, {rz: 90deg}] = translate, then turn about the new z
    T = [[0, -1, 0, 100], [1, 0, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1]]
    # products of Rz(pi/2) (cos = 6e-17) with a 100 translation: errors ~ 100 x 6e-17 = 6e-15
    # (measured 6e-17), atol 1e-13; the other order is off by 100 (far outside allclose's 1e-5)
    np.testing.assert_allclose(parse_transform([{"tx": 100}, {"rz": "90deg"}]), T, atol=1e-13)
    # ... and not the other order
    assert not np.allclose(parse_transform([{"rz": "90deg"}, {"tx": 100}]), T)
    doc = base()
    elements(doc)[1]["fixed"] = {"matrix": T}
    a = load(tmp_path, doc)
    elements(doc)[1]["fixed"] = [{"tx": 100}, {"rz": "90deg"}]
    b = load(tmp_path, doc)
    np.testing.assert_allclose(a.chains[0].constants, b.chains[0].constants, atol=1e-13)
    np.testing.assert_array_equal(a.chains[0].op_axes, b.chains[0].op_axes)


def test_identity_transforms():
    for value in (None, [], {"tx": 0}, [{"rz": 0}, {"ty": 0.0}]):
        np.testing.assert_array_equal(parse_transform(value), np.eye(4))


@pytest.mark.parametrize("T, why", [
    ([[2, 0, 0, 0], [0, 1, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1]], "not orthonormal"),
    ([[1, 0, 0, 0], [0, 1, 0, 0], [0, 0, 1, 0], [0, 0, 1, 1]], r"its last row is \[0.0, 0.0, 1.0, 1.0\]"),
    ([[-1, 0, 0, 0], [0, 1, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1]], "determinant -1"),
    ([[0.7071, -0.7071, 0, 0], [0.7071, 0.7071, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1]],
     "at least 9 digits"),
])
def test_non_rigid_matrix(tmp_path, T, why):
    doc = base()
    elements(doc)[1]["fixed"] = {"matrix": T}
    bad(tmp_path, doc, r"matrix must be a rigid transform \(orthonormal rotation with determinant "
                       r"\+1 and last row \[0, 0, 0, 1\]\): .*" + why, chain="left", element=1,
        key="fixed")


# -- elements -----------------------------------------------------------------------------------
def test_element_with_no_kind(tmp_path):
    doc = base()
    elements(doc).insert(2, {"stiffness": 5.0})
    bad(tmp_path, doc, r"an element needs exactly one of the keys actuator, fixed, spring, spring1, "
                       r"passive, parallelogram, link, urdf, dh, mass, found none \(unknown keys: stiffness\)", chain="left", element=2)
    doc = base()
    elements(doc).append({})
    bad(tmp_path, doc, "found none", chain="left", element=7)


def test_element_with_two_kinds(tmp_path):
    doc = base()
    elements(doc)[2] = {"spring": "joint", "passive": "rz"}
    bad(tmp_path, doc, "an element needs exactly one of the keys .*, found spring, passive",
        chain="left", element=2)


def test_element_not_a_mapping(tmp_path):
    doc = base()
    elements(doc)[4] = "fixed"
    bad(tmp_path, doc, "an element must be a mapping", chain="left", element=4)


def test_passive_initial_of_wrong_length(tmp_path):
    doc = base()
    elements(doc)[3]["initial"] = [0.1]
    bad(tmp_path, doc, r"initial needs one value per passive axis \(2\), got 1", chain="left",
        element=3, key="initial")
    elements(doc)[3]["initial"] = [0.1, 0.2, 0.3]
    bad(tmp_path, doc, r"per passive axis \(2\), got 3", chain="left", element=3, key="initial")
    elements(doc)[3]["initial"] = 0.1
    bad(tmp_path, doc, r"per passive axis \(2\), got 1", chain="left", element=3, key="initial")


def test_initial_values(tmp_path):
    doc = base()
    elements(doc)[0]["initial"] = -25.0
    elements(doc)[3]["initial"] = ["10deg", 0.2]
    elements(doc)[6]["passive"] = "ry"
    elements(doc)[6]["initial"] = "-10deg"
    chain = load(tmp_path, doc).chains[0]
    # -25.0 read exactly (default rtol only a bound)
    np.testing.assert_allclose(chain.initial[chain.actuated], [-25.0])
    # "10deg" -> 10 * pi / 180: one or two roundings, within 5 ulps (rtol 1e-15)
    np.testing.assert_allclose(chain.initial[chain.passive], [math.pi / 18, 0.2, -math.pi / 18],
                               rtol=1e-15)
    np.testing.assert_array_equal(chain.initial[chain.theta], 0.0)


def test_element_name_must_be_a_string(tmp_path):
    doc = base()
    elements(doc)[0]["name"] = 7
    bad(tmp_path, doc, "name must be a string, got 7", chain="left", element=0, key="name")


# -- chains -------------------------------------------------------------------------------------
def test_duplicate_chain_names(tmp_path):
    doc = base()
    doc["chains"].append(yaml.safe_load(yaml.safe_dump(doc["chains"][0])))
    bad(tmp_path, doc, r"chain names must be unique; chains\[0\] and chains\[1\] are both named "
                       "'left'", chain="left", key="name")


def test_chain_without_name(tmp_path):
    doc = base()
    del doc["chains"][0]["name"]
    bad(tmp_path, doc, r"every chain needs a name \(a non-empty string\); it has none",
        chain="chains[0]", key="name")
    doc["chains"][0]["name"] = 12
    bad(tmp_path, doc, "every chain needs a name .*; got 12", chain="chains[0]", key="name")


def test_empty_chains(tmp_path):
    doc = base()
    doc["chains"][0]["elements"] = []
    bad(tmp_path, doc, "a chain needs a non-empty list of elements", chain="left", key="elements")
    del doc["chains"][0]["elements"]
    bad(tmp_path, doc, "a chain needs a non-empty list of elements", chain="left", key="elements")
    doc["chains"] = []
    bad(tmp_path, doc, "the robot file needs a non-empty list of chains", key="chains")
    del doc["chains"]
    bad(tmp_path, doc, "the robot file needs a non-empty list of chains", key="chains")


def test_chain_of_fixed_transforms_only(tmp_path):
    doc = base()
    doc["chains"][0]["elements"] = [{"fixed": {"tx": 10}}]
    bad(tmp_path, doc, "chain has no joints or springs: it would be rigid", chain="left")


def test_structurally_rigid_chain(tmp_path):
    # actuator tx and a U joint (rz, ry) at the tool point: springs + passive span tx, rz, ry only
    doc = base()
    doc["chains"][0]["elements"] = [{"actuator": "tx", "stiffness": 1000.0},
                                    {"fixed": {"tx": 100}}, {"passive": ["rz", "ry"]}]
    doc["chains"][0]["tool"] = []
    err = bad(tmp_path, doc, "its virtual springs and passive joints span only 3 of 6 twist "
                             "directions at every configuration, so the chain would be rigid "
                             r"along: ty; tz; rx \(.*\)\. Add a virtual spring", chain="left",
              exc=ChainRigidityError)
    assert isinstance(err, ModelError) and isinstance(err, PkmstiffError)
    missing = np.asarray(err.missing)
    assert missing.shape == (3, 6)
    # the reported directions are exactly the complement of span{tx, rz, ry}
    expected = np.zeros((3, 6))
    expected[[0, 1, 2], [1, 2, 3]] = 1.0
    # axis-aligned chain at its initial posture (entries 0, +-1, lengths): the SVD basis and its
    # echelon form are exact up to round-off (cut to 0 below 1e-12; measured exactly 0): 1e-9
    np.testing.assert_allclose(np.abs(missing @ expected.T), np.eye(3)[[0, 1, 2]], atol=1e-9)


def test_structurally_rigid_chain_without_link_springs(tmp_path):
    # the base chain without its two 6-dof springs: actuator tx, U joint, link, U joint at the tool.
    # Twists at the tool point (x = 300 in the chain, world axes): tx, rz and ry 200 mm away,
    # ry and rz at the tool -> span tx ty tz ry rz; rx is missing
    doc = base()
    del elements(doc)[5], elements(doc)[2]
    doc["chains"][0]["tool"] = []
    err = bad(tmp_path, doc, "span only 5 of 6 twist directions .* rigid along: rx ",
              chain="left", exc=ChainRigidityError)
    # as above: exact up to round-off (measured exactly 0)
    np.testing.assert_allclose(np.abs(err.missing), [[0, 0, 0, 1, 0, 0]], atol=1e-9)


def test_structurally_rigid_chain_mixed_directions(tmp_path):
    # actuator tx and one revolute rz 200 mm before the tool point: offers tx and (200 ty + rz);
    # the 4 missing directions mix ty and rz, and none of them lies in what the chain offers
    doc = base()
    doc["chains"][0]["elements"] = [{"actuator": "tx", "stiffness": 1000.0},
                                    {"fixed": {"tx": 100}}, {"passive": "rz"},
                                    {"fixed": {"tx": 200}}]
    doc["chains"][0]["tool"] = []
    err = bad(tmp_path, doc, "span only 2 of 6 twist directions", chain="left",
              exc=ChainRigidityError)
    offer = np.array([[1, 0, 0, 0, 0, 0], [0, 200, 0, 0, 0, 1]], dtype=float)
    assert err.missing.shape == (4, 6)
    assert np.linalg.matrix_rank(np.vstack([offer, err.missing])) == 6


# -- YAML anchors, the shipped example ----------------------------------------------------------
ANCHORS_YAML = textwrap.dedent("""\
    format: pkmstiff/1
    name: two legs
    springs:
      s: {compliance: [[1.0e-3,0,0,0,0,0],[0,1.0e-3,0,0,0,0],[0,0,1.0e-3,0,0,0],
                       [0,0,0,1.0e-6,0,0],[0,0,0,0,1.0e-6,0],[0,0,0,0,0,1.0e-6]]}
    chains:
      - name: a
        elements: &leg
          - {actuator: tx, stiffness: 500, initial: -100}
          - fixed: [{ry: -90deg}, {tx: 80}]
          - spring: s
          - passive: [rz, ry]
          - fixed: {tx: 100}
      - name: b
        base: [{rz: 90deg}]
        elements: *leg
        tool: [{rz: -90deg}]
      - &c
        name: c
        base: {rz: 180deg}
        elements: *leg
      - <<: *c
        name: d
    """)


def test_yaml_anchors_and_aliases(tmp_path):
    robot = load(tmp_path, ANCHORS_YAML)
    a, b, c, d = robot.chains
    assert [ch.name for ch in robot.chains] == ["a", "b", "c", "d"]
    for other in (b, c, d):
        np.testing.assert_array_equal(other.op_axes, a.op_axes)
        np.testing.assert_array_equal(other.incidence, a.incidence)
        np.testing.assert_array_equal(other.initial, a.initial)
        # aliased element lists parse to the same constants: identical (default rtol a bound)
        np.testing.assert_allclose(other.constants[1:-1], a.constants[1:-1])
        np.testing.assert_array_equal(other.spring_stiffness, a.spring_stiffness)
    assert a.initial[a.actuated] == [-100.0]
    Rz90 = [[0, -1, 0, 0], [1, 0, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1]]
    # Rz(90deg) parsed (cos = 6e-17) times translations of ~ 100: ~ 6e-15, atol 1e-13 (constants
    # copied from an alias: identical, default rtol only a bound)
    np.testing.assert_allclose(b.constants[0], np.array(Rz90) @ a.constants[0], atol=1e-13)
    np.testing.assert_allclose(b.constants[-1], a.constants[-1] @ np.array(Rz90).T, atol=1e-13)
    # a merged mapping (<<: *c) may override a key; d is c with another name
    np.testing.assert_allclose(d.constants, c.constants)
    # compliance 1e-3 / 1e-6 on the diagonal -> stiffness 1e3 / 1e6 (a diagonal inverse: ~ 1 ulp)
    np.testing.assert_allclose(np.diag(a.springs[1].stiffness), [1e3] * 3 + [1e6] * 3, rtol=1e-12)


def test_shipped_orthoglide_example():
    from pathlib import Path

    path = Path(__file__).resolve().parents[1] / "examples" / "orthoglide_3puu.yaml"
    robot = pkmstiff.load(path)
    assert [c.name for c in robot.chains] == ["x", "y", "z"]
    x, y, z = robot.chains
    for other in (y, z):  # the three chains reuse one element list (*chain)
        np.testing.assert_array_equal(other.op_axes, x.op_axes)
        # one aliased element list: identical constants (default rtol a bound)
        np.testing.assert_allclose(other.constants[1:-1], x.constants[1:-1])


def test_robot_from_dict_without_a_file():
    doc = base()
    robot = pkmstiff.robot_from_dict(doc)
    assert robot.source is None and robot.name == "test arm"
    doc["chains"][0]["elements"][0]["actuator"] = "q"
    with pytest.raises(RobotFileError, match=r"^chain 'left', element 0, key 'actuator': unknown "):
        pkmstiff.robot_from_dict(doc)
    with pytest.raises(RobotFileError, match="the robot file must be a mapping"):
        pkmstiff.robot_from_dict(["not", "a", "mapping"], source="x.yaml")


def test_name_defaults_to_file_stem(tmp_path):
    doc = base()
    del doc["name"]
    path = write(tmp_path, doc, name="my_robot.yaml")
    assert pkmstiff.load(path).name == "my_robot"
    doc["name"] = ["list"]
    bad(tmp_path, doc, r"name must be a string, got \['list'\]", key="name")
