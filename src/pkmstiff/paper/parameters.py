"""The physical parameters of the paper's identification: where each one sits in the two example
robot files (with its factor), its bounds and unit, the documented neutral start, and what is held
fixed (and why)."""

from __future__ import annotations

import math
from dataclasses import dataclass

__all__ = ["FitParameter", "FIT_PARAMETERS", "FOOT_OFFSET", "OPTIONAL_PARAMETERS", "FIT_START",
           "FIXED_PARAMETERS"]


@dataclass(frozen=True)
class FitParameter:
    """One physical parameter of the joint fit.

    paths: {robot: ((path, factor), ...)}: the number at ``path`` in that robot's file is
    ``factor * value`` (paths of one robot are tied; a YAML alias shares a value between chains).
    bounds: (lower, upper) in ``unit`` (the fit is in log p, so p stays positive).
    """

    name: str
    unit: str
    paths: dict
    bounds: tuple
    note: str = ""


_BAR = 1.0 / math.sqrt(2.0)   # bar diameter / limb diameter: half the cross-section area

#: the parameters identified from the paper's unloaded rows (paths in the shipped examples)
FIT_PARAMETERS = (
    FitParameter("actuator stiffness", "N/mm",
                 {"3-PUU": (("chains[0].elements[0].stiffness", 1.0),),
                  "3-PRPaR": (("chains[0].elements[0].stiffness", 1.0),)},
                 (1e3, 1e5), "servo loop and screw transmission of a machine-tool axis"),
    FitParameter("foot length", "mm",
                 {"3-PUU": (("chains[0].elements[1].fixed[1].tx", 1.0), ("springs.foot.beam.length", 1.0)),
                  "3-PRPaR": (("chains[0].elements[1].fixed[1].tx", 1.0), ("springs.foot.beam.length", 1.0))},
                 (20.0, 400.0), "foot arm along the actuator axis (geometry and beam length tied)"),
    FitParameter("foot depth", "mm",
                 {"3-PUU": (("springs.foot.beam.section.rectangle.height", 1.0),),
                  "3-PRPaR": (("springs.foot.beam.section.rectangle.height", 1.0),)},
                 (5.0, 100.0), "foot section along the foot's offset"),
    FitParameter("foot thickness", "mm",
                 {"3-PUU": (("springs.foot.beam.section.rectangle.width", 1.0),),
                  "3-PRPaR": (("springs.foot.beam.section.rectangle.width", 1.0),)},
                 (5.0, 100.0), "foot section along the first joint axis"),
    FitParameter("leg diameter", "mm",
                 {"3-PUU": (("springs.leg.beam.section.circle.diameter", 1.0),),
                  "3-PRPaR": (("springs.bar.beam.section.circle.diameter", _BAR),)},
                 (8.0, 40.0), "3-PUU limb; each 3-PRPaR bar has 1/sqrt(2) of it (half the area)"),
    FitParameter("platform offset", "mm",
                 {"3-PUU": (("chains[0].elements[8].fixed.tx", 1.0),),
                  "3-PRPaR": (("chains[0].elements[7].fixed.tx", 1.0),)},
                 (10.0, 100.0), "platform joint centre to the tool point"),
    FitParameter("parallelogram width", "mm",
                 {"3-PRPaR": (("chains[0].elements[5].parallelogram.width", 1.0),)},
                 (20.0, 300.0), "distance between the parallelogram's bars"),
)

#: the foot offset (leg line to actuator axis: the base offset of the three chains and the foot's
#: rigid offset arm, tied), held fixed in the shipped fit; ``pkmstiff paper --identify
#: --free-offset`` frees it to show that it is not identifiable
FOOT_OFFSET = FitParameter(
    "foot offset", "mm",
    {r: (("chains[0].base.tz", 1.0), ("chains[1].base[2].tz", 1.0), ("chains[2].base[2].tz", 1.0),
         ("chains[0].elements[3].fixed[1].tz", -1.0)) for r in ("3-PUU", "3-PRPaR")},
    (20.0, 200.0), "leg line to actuator axis (base offsets and the foot's offset arm tied)")
OPTIONAL_PARAMETERS = (FOOT_OFFSET,)

#: the documented neutral start of the fit (the plausible guesses the examples had before)
FIT_START = {"actuator stiffness": 4391.33, "foot length": 100.0, "foot depth": 40.0,
             "foot thickness": 30.0, "leg diameter": 15.6, "platform offset": 30.0,
             "parallelogram width": 60.0, "foot offset": 80.0}

#: held fixed: not identifiable from the unloaded blocks (or given by the paper); for the report
FIXED_PARAMETERS = (
    ("leg length", "310.25 mm", "given by the paper (joint centre to joint centre, both robots)"),
    ("foot offset", "80 mm", "leg line to actuator axis; freed (--free-offset) it lowers the rms "
                             "only to 1.5 %, trades with the actuator stiffness and the foot arm "
                             "(correlations 0.99) and drives the actuator stiffness to its bound"),
    ("foot offset arm", "rigid", "its compliance is not separable from the foot arm's"),
    ("material", "aluminium, E = 70000 N/mm2, G = 26000 N/mm2",
     "only E x section is determined; E and the section dimensions trade exactly"),
    ("joint axes", "U joints / R joints along the world axes, legs along the actuator axes at Q0",
     "the Orthoglide's geometry"),
    ("handedness", "chain x: offset along +z, first joint axis along y",
     "not determined by Tables 1-2: the mirror image (pkmstiff paper --mirror) has the same "
     "unloaded blocks, the same loaded blocks and F to 0.1 %, and opposite moments M; this hand "
     "gives M the paper's sign at Q1 and Q2 (the one choice informed by Table 3)"),
)

