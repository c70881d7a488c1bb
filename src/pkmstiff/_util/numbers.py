"""Numbers as users write them in YAML and CSV files (leaf module).

PyYAML follows YAML 1.1, where ``7e4`` and ``2.1e5`` (no dot, or no exponent sign) are strings, not
numbers; every reader of pkmstiff accepts them as numbers through :data:`FLOAT`, and angles written
``'90deg'`` or ``'1.2rad'`` through :data:`ANGLE`.
"""

from __future__ import annotations

import math
import re

import numpy as np

__all__ = ["NUMBER", "FLOAT", "ANGLE", "MAX_NUMBER_TEXT", "FLOAT_MAX", "scalar"]

#: a decimal number literal: optional sign, digits with an optional dot, optional exponent
NUMBER = r"[-+]?(?:\d+\.?\d*|\.\d+)(?:[eE][-+]?\d+)?"
#: a whole string that is a number (surrounding blanks allowed)
FLOAT = re.compile(rf"^\s*{NUMBER}\s*$")
#: a whole string that is an angle with its unit: group 1 the number, group 2 ``deg`` or ``rad``
ANGLE = re.compile(rf"^\s*({NUMBER})\s*(deg|rad)\s*$")
#: longer strings are not tried as numbers (the patterns above backtrack quadratically on a long
#: run of digits that does not match; no sensible number needs more characters)
MAX_NUMBER_TEXT = 400
#: the largest finite float
FLOAT_MAX = float(np.finfo(float).max)


def scalar(value):
    """A float from a parsed YAML value: an int/float (not a bool), a numeric string or an angle
    string (returned in rad); None when the value is not a number."""
    if isinstance(value, bool):
        return None
    if isinstance(value, (int, float, np.integer, np.floating)):
        return float(value)
    if isinstance(value, str) and len(value) <= MAX_NUMBER_TEXT:
        if FLOAT.match(value):
            return float(value)
        m = ANGLE.match(value)
        if m:
            v = float(m.group(1))
            return math.radians(v) if m.group(2) == "deg" else v
    return None
