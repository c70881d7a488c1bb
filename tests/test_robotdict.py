"""The one grammar of parameter paths (pkmstiff.robotdict), shared by identify and sweep."""

import pytest

from pkmstiff import identify, sweep
from pkmstiff.errors import ModelError
from pkmstiff.robotdict import format_path, parse_path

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
