"""Tolerance studies (issue 16, item 3: the geometry perturbation usable in sweeps): a study's
``tolerances`` evaluate every design variant once per seed, with the errors of
:func:`pkmstiff.robotdict.perturb_geometry` drawn from the seed; checked against robots built by
hand from ``perturb_geometry`` at the same points (one pose at a time), and for the errors being
the same for every design variant of a seed (common random numbers)."""

from __future__ import annotations

import copy
import warnings
from pathlib import Path

import numpy as np
import pytest
import yaml

from pkmstiff.errors import StudyFileError
from pkmstiff.robotdict import perturb_geometry
from pkmstiff.robotfile import read_robot_dict, robot_from_dict
from pkmstiff.sweep import run_study, study_from_dict

ROOT = Path(__file__).resolve().parents[1]
ORTHOGLIDE = ROOT / "examples" / "orthoglide_3puu.yaml"
HEXAPOD = ROOT / "examples" / "gough_stewart_6ups.yaml"
POINTS = [[0.0, 0.0, 0.0], [40.0, -30.0, 20.0]]


def study(**changes):
    d = {"format": "pkmstiff-study/1", "robot": str(ORTHOGLIDE),
         "variables": [{"name": "leg_d", "path": "springs.leg.beam.section.circle.diameter",
                        "values": [12.0, 16.0]}],
         "tolerances": {"translation": 0.05, "seeds": 3},
         "points": {"list": POINTS}, "indices": ["c_tx", "c_ty", "c_tz", "k_tran_min"]}
    d.update(changes)
    return study_from_dict(d)


def _by_hand(path, leg_d, seed, translation, rotation, point):
    data = read_robot_dict(path)
    if leg_d is not None:
        data["springs"]["leg"]["beam"]["section"]["circle"]["diameter"] = leg_d
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        robot = robot_from_dict(perturb_geometry(data, translation=translation,
                                                 rotation=rotation, seed=seed), str(path))
    C = robot.stiffness(robot.posture(np.array(point))).compliance
    return C


def test_every_design_variant_once_per_seed():
    s = study()
    assert [v.name for v in s.variables] == ["leg_d", "seed"]
    assert s.n_variants == 6
    assert s.variants() == [(12.0, 0), (12.0, 1), (12.0, 2), (16.0, 0), (16.0, 1), (16.0, 2)]
    assert study(tolerances={"translation": 0.05, "seeds": [4, 9]}).variants()[:2] == [
        (12.0, 4), (12.0, 9)]


def test_a_tolerance_study_equals_perturbed_robots_built_by_hand():
    s = study()
    result = run_study(s, n_jobs=1)
    assert (result.status == 0).all()
    for v, (leg_d, seed) in enumerate(s.variants()):
        for k, point in enumerate(POINTS):
            C = _by_hand(ORTHOGLIDE, leg_d, seed, 0.05, 0.0, point)
            # the same library calls on the same numbers, the map's IK started elsewhere
            # (continuation): the IK's 1e-10 L closure moves C by ~1e-10 relative
            np.testing.assert_allclose(result.values[v, k, :3], np.diag(C)[:3],
                                       rtol=1e-8)                  # 100x the IK's 1e-10
    # the errors differ between seeds (the compliance moves), and not with the design variable
    assert not np.allclose(result.values[0, 1], result.values[1, 1], rtol=1e-9)  # 0.05 mm errs


def test_a_seed_gives_every_design_variant_the_same_errors():
    s = study()
    a, b = s.robot_dict((12.0, 1)), s.robot_dict((16.0, 1))
    fixed_a = [e for c in a["chains"] for e in c["elements"] if "fixed" in e]
    fixed_b = [e for c in b["chains"] for e in c["elements"] if "fixed" in e]
    assert fixed_a == fixed_b
    assert fixed_a != [e for c in s.robot_dict((12.0, 2))["chains"] for e in c["elements"]
                       if "fixed" in e]


def test_rotation_tolerances_of_a_six_dof_robot():
    """A hexapod commands its whole pose, so its perturbed robots reach the same poses, with
    rotation errors too."""
    s = study(robot=str(HEXAPOD), variables=[], tolerances={"translation": 0.02, "rotation": 1e-3,
                                                             "seeds": 2},
              points={"list": [[0.0, 0.0, 700.0]]})
    result = run_study(s, n_jobs=1)
    assert (result.status == 0).all()
    for v, (seed,) in enumerate(s.variants()):
        C = _by_hand(HEXAPOD, None, seed, 0.02, 1e-3, [0.0, 0.0, 700.0])
        np.testing.assert_allclose(result.values[v, 0, :3], np.diag(C)[:3],
                                   rtol=1e-8)                      # 100x the IK's 1e-10


@pytest.mark.parametrize("tolerances,key", [
    ({"translation": -1.0, "seeds": 2}, "tolerances"),
    ({"translation": 0.0, "rotation": 0.0, "seeds": 2}, "tolerances"),
    ({"translation": 0.1}, "tolerances.seeds"),
    ({"translation": 0.1, "seeds": 0}, "tolerances.seeds"),
    ({"translation": 0.1, "seeds": [1, 1]}, "tolerances.seeds"),
    ({"translation": 0.1, "seeds": 3, "sigma": 2}, "tolerances.sigma"),
    ([0.1, 3], "tolerances"),
])
def test_bad_tolerances_name_the_key(tolerances, key):
    with pytest.raises(StudyFileError) as info:
        study(tolerances=tolerances)
    assert info.value.key == key, str(info.value)


def test_the_study_file_reads_tolerances(tmp_path):
    d = {"format": "pkmstiff-study/1", "robot": str(ORTHOGLIDE),
         "tolerances": {"translation": "5e-2", "rotation": 0, "seeds": 2},
         "points": {"list": POINTS[:1]}}
    path = tmp_path / "study.yaml"
    path.write_text(yaml.safe_dump(d))
    from pkmstiff.sweep import load_study

    s = load_study(path)
    assert s.variants() == [(0,), (1,)]
    assert copy.deepcopy(s.to_dict())["variables"][0]["name"] == "seed"
