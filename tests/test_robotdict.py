"""The one grammar of parameter paths (pkmstiff.robotdict), shared by identify and sweep."""

import pytest

from pkmstiff import identify, sweep
from pkmstiff.errors import ModelError, ParameterPathError
from pkmstiff.robotdict import assign, canonical, format_path, locate, lookup, parse_path

GOOD = {
    "springs.leg.scale": ("springs", "leg", "scale"),
    "chains[0].elements[10].stiffness": ("chains", 0, "elements", 10, "stiffness"),
    "springs.foot.stiffness[3][3]": ("springs", "foot", "stiffness", 3, 3),
    "chains[-1].elements[0].stiffness": ("chains", -1, "elements", 0, "stiffness"),
    'springs["odd.name"].scale': ("springs", "odd.name", "scale"),
    " springs . leg . scale ": ("springs", "leg", "scale"),
}


@pytest.mark.parametrize("text", list(GOOD))
def test_parse_and_format(text):
    tokens = parse_path(text)
    assert tokens == GOOD[text]
    assert parse_path(format_path(tokens)) == tokens


@pytest.mark.parametrize("text, where", [
    ("springs..leg", "character 9"), ("springs.leg.", "ends with"), ("chains[x]", "[x]"),
    ("[0].a", "starts with a key"), ("a[0", "not closed"), ("a]b", "unmatched"),
    ("a.[0]", "'.' followed by '['"), ("a[0]b", "expected '.' or '['"), ("", "non-empty"),
])
def test_malformed_paths_name_the_place(text, where):
    with pytest.raises(ModelError, match="path") as info:
        parse_path(text)
    assert where in str(info.value)
    assert isinstance(info.value, ValueError)


def test_identify_and_sweep_use_the_one_parser():
    assert identify.parse_path is parse_path and sweep.parse_path is parse_path
    data = {"chains": [{"elements": [{"stiffness": 1.0}, {"stiffness": 2.0}]}]}
    sweep.set_parameter(data, "chains[-1].elements[-1].stiffness", 5.0)
    assert data["chains"][0]["elements"][1]["stiffness"] == 5.0
    identify.set_value(data, 'chains[0]["elements"][0].stiffness', 7.0)
    assert data["chains"][0]["elements"][0]["stiffness"] == 7.0


# -- the one editor: lookup / assign / locate / canonical ---------------------------------------------


def robot_dict():
    shared = [{"stiffness": 1.0}, {"stiffness": 2.0}]
    return {"chains": [{"name": "a", "elements": shared}, {"name": "b", "elements": shared},
                       {"name": "c", "elements": [{"stiffness": 3.0}]}],
            "springs": {"leg": {"scale": 1.5, "beam": {"length": 120.0}},
                        "foot": {"stiffness": [[1, 2], [3, 4]]}, "odd.name": {"scale": 2}},
            "numbered": {1: "one", "2": "two"}}


@pytest.mark.parametrize("text, value", [
    ("springs.leg.scale", 1.5),
    ("chains[0].elements[1].stiffness", 2.0),
    ("chains[-1].elements[-1].stiffness", 3.0),       # negative indices count from the end
    ("chains[-3].name", "a"),
    ("springs.foot.stiffness[1][0]", 3),
    ("springs.foot.stiffness[-1][-1]", 4),
    ('springs["odd.name"].scale', 2),
    ("numbered[1]", "one"), ("numbered.1", "one"), ("numbered[2]", "two"),
])
def test_lookup(text, value):
    data = robot_dict()
    assert lookup(data, parse_path(text)) == value
    assert lookup(data, text) == value                # a string is parsed first


def test_lookup_default_only_for_a_missing_last_key():
    data = robot_dict()
    assert lookup(data, ("springs", "foot", "scale"), default=1.0) == 1.0
    assert "scale" not in data["springs"]["foot"]     # a lookup never creates anything
    with pytest.raises(ParameterPathError, match="springs has no key 'nope'"):
        lookup(data, ("springs", "nope", "scale"), default=1.0)
    with pytest.raises(ParameterPathError, match=r"no \[5\]"):
        lookup(data, ("chains", 5), default=None)


def test_assign_in_place_follows_aliases():
    data = robot_dict()
    assert assign(data, parse_path("chains[0].elements[-1].stiffness"), 9.0) is data
    assert data["chains"][1]["elements"][1]["stiffness"] == 9.0  # shared by both chains
    assign(data, ("springs", "foot", "stiffness", -1, 0), 7)
    assert data["springs"]["foot"]["stiffness"] == [[1, 2], [7, 4]]
    assign(data, ("numbered", 1), "uno")
    assert data["numbered"] == {1: "uno", "2": "two"}


def test_assign_may_add_the_last_key_of_a_mapping_only():
    data = robot_dict()
    assign(data, "springs.foot.model", "timoshenko")
    assert data["springs"]["foot"]["model"] == "timoshenko"
    with pytest.raises(ParameterPathError, match="springs.leg has no key 'modle'"):
        assign(data, "springs.leg.modle", 1, create=False)
    with pytest.raises(ParameterPathError, match=r"'springs.nope.model': springs has no key 'nope'"):
        assign(data, "springs.nope.model", 1)
    with pytest.raises(ParameterPathError, match=r"chains has 3 items, no \[3\] \(out of range: "
                                                 r"indices -3..2\)"):
        assign(data, "chains[3]", {})                 # nothing is appended to a list
    assert len(data["chains"]) == 3
    with pytest.raises(ParameterPathError, match=r"springs.leg is a mapping, not a list, so it has "
                                                 r"no index \[0\]"):
        assign(data, "springs.leg[0]", 1)             # nor is a number key added to a mapping


@pytest.mark.parametrize("text, message", [
    ("springs.lge.scale", ("parameter path 'springs.lge.scale': springs has no key 'lge' (did you "
                           "mean 'leg'?); its keys: foot, leg, odd.name")),
    ("chains[7].name", ("parameter path 'chains[7].name': chains has 3 items, no [7] (out of range: "
                        "indices -3..2)")),
    ("chains[-4].name", "chains has 3 items, no [-4]"),
    ("chains.elements", ("chains is a list of 3 items, not a mapping, so it has no key 'elements'; "
                         "address an item with [i] (e.g. chains[0])")),
    ("springs.leg.beam.length.x", ("springs.leg.beam.length is a float, not a mapping, so it has "
                                   "no key 'x'")),
    ("springs.leg.beam.length[0]", ("springs.leg.beam.length is a float (120.0), not a list, so "
                                    "it has no index [0]")),
    ("springs.leg[0]", ("springs.leg is a mapping, not a list, so it has no index [0]; its keys: "
                        "beam, scale")),
    ("nope", "the top level has no key 'nope'"),
])
def test_errors_name_the_path_and_the_failing_step(text, message):
    data = robot_dict()
    for edit in (lambda: lookup(data, parse_path(text)), lambda: assign(data, text, 1, create=False)):
        with pytest.raises(ParameterPathError) as info:
            edit()
        assert message in str(info.value)
        assert info.value.path == text and isinstance(info.value, ValueError)
    assert data == robot_dict()                       # a failed edit changes nothing


def test_error_type_passed_in():
    data = robot_dict()
    with pytest.raises(ModelError, match="springs has no key 'lge'") as info:
        lookup(data, "springs.lge.scale", error=lambda m: ModelError(m, file="robot.yaml"))
    assert info.value.file == "robot.yaml" and not isinstance(info.value, ParameterPathError)
    with pytest.raises(KeyError):
        assign(data, "chains[9]", 1, error=KeyError)
    with pytest.raises(ModelError, match="malformed"):        # a bad string: parse_path's error
        lookup(data, "springs..leg")
    with pytest.raises(ModelError, match="no step"):
        lookup(data, ())


def test_locate_and_canonical():
    data = robot_dict()
    container, key = locate(data, "chains[-1].elements[0].stiffness")
    assert container is data["chains"][2]["elements"][0] and key == "stiffness"
    assert locate(data, "chains[-1]") == (data["chains"], -1)
    assert locate(data, "springs.leg.new", create=True) == (data["springs"]["leg"], "new")
    assert canonical(data, parse_path("chains[-1].elements[-1].stiffness")) == (
        "chains", 2, "elements", 0, "stiffness")
    assert canonical(data, "numbered[2]") == ("numbered", "2")
    assert canonical(data, "chains[0].elements[-1]") == ("chains", 0, "elements", 1)
    assert canonical(data, "springs.foot.stiffness[-2][-1]") == ("springs", "foot", "stiffness", 0, 1)
