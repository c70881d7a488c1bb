"""Parameter paths into a parsed robot file (or study) dict: one grammar for every command that
changes a robot file's numbers (``pkmstiff identify``, ``pkmstiff sweep``).

Grammar: keys separated by dots, list indices in brackets, quoted keys in brackets for names with
dots or brackets::

    springs.leg.scale
    chains[0].elements[10].stiffness
    springs.foot.stiffness[3][3]        # row 3, column 3 of a matrix
    chains[-1].elements[0].stiffness    # negative indices count from the end
    springs["odd.name"].scale

A path is parsed into a tuple of keys (str) and list indices (int); :func:`format_path` writes
such a tuple back.
"""

from __future__ import annotations

import re

from .errors import ModelError

__all__ = ["parse_path", "format_path"]

_INDEX = re.compile(r"-?\d+")
_PLAIN_KEY = re.compile(r"[^.\[\]\s'\"]+")


def parse_path(path: str) -> tuple:
    """Split a parameter path into keys (str) and list indices (int).

    Raises
    ------
    ModelError
        A malformed path (a ``ValueError`` too; the ``key`` attribute is the path), with the
        character where it goes wrong.
    """
    def bad(why):
        return ModelError(f"malformed parameter path {path!r}: {why}; write keys separated by "
                          "dots and list indices in brackets, e.g. 'chains[0].elements[0].stiffness'",
                          key=path)

    if not isinstance(path, str) or not path.strip():
        raise ModelError(f"a parameter path is a non-empty string like "
                         f"'springs.leg.beam.section.circle.diameter', got {path!r}",
                         key=path if isinstance(path, str) else None)
    s = path.strip()
    i, tokens, after_dot = 0, [], False
    while i < len(s):
        c = s[i]
        if c == "[":
            if after_dot:
                raise bad(f"'.' followed by '[' at character {i + 1}")
            if not tokens:
                raise bad(f"a path starts with a key, not with '[' (character {i + 1})")
            j = s.find("]", i)
            if j < 0:
                raise bad(f"'[' at character {i + 1} is not closed")
            inner = s[i + 1:j].strip()
            if len(inner) >= 2 and inner[0] in "'\"" and inner[-1] == inner[0]:
                tokens.append(inner[1:-1])
            elif _INDEX.fullmatch(inner):
                tokens.append(int(inner))
            else:
                raise bad(f"[{inner}] at character {i + 1} is neither a list index nor a quoted key")
            i = j + 1
        elif c == ".":
            if not tokens or after_dot:
                raise bad(f"empty key before the '.' at character {i + 1}")
            after_dot = True
            i += 1
            continue
        elif c == "]":
            raise bad(f"unmatched ']' at character {i + 1}")
        else:
            if tokens and not after_dot:
                raise bad(f"expected '.' or '[' at character {i + 1}")
            j = i
            while j < len(s) and s[j] not in ".[]":
                j += 1
            key = s[i:j].strip()
            if not key:
                raise bad(f"empty key at character {i + 1}")
            tokens.append(key)
            i = j
        after_dot = False
    if after_dot:
        raise bad("it ends with '.'")
    return tuple(tokens)


def format_path(tokens) -> str:
    """The path text of a token tuple (keys with dots or brackets quoted); '' for no tokens."""
    out = ""
    for t in tokens:
        if isinstance(t, int):
            out += f"[{t}]"
        elif _PLAIN_KEY.fullmatch(t):
            out += ("." if out else "") + t
        else:
            out += f"[{t!r}]"
    return out
