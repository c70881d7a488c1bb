"""The numbers of a robot file's parsed dict that identification changes, addressed by parameter
paths (:mod:`pkmstiff.robotdict`'s grammar): where a path's number is, reading and setting it.

Each step of a path is :func:`pkmstiff.robotdict.locate`'s (the one editor of robot dicts),
under identification's rules (``docs/identification.md``), which differ from robotdict's own:

- list indices follow robotdict's one rule: 0-based, negative ones count from the end;
- only a spring's ``scale`` (``springs.NAME.scale``) may be addressed where the file has none
  (it reads as 1); robotdict would let any missing last key of a mapping be created;
- an off-diagonal entry ``[i][j]`` of a spring's ``stiffness:`` or ``compliance:`` matrix has a
  symmetric partner ``[j][i]`` that is set with it;
- errors are :class:`~pkmstiff.errors.ModelError` naming the path (``key``) and the file, in the
  words ``docs/identification.md`` quotes (``no key 'lge' in springs (keys there: foot, leg);
  did you mean 'leg'?``).
"""

from __future__ import annotations

import difflib

from .. import robotdict
from .._util.numbers import scalar
from ..errors import ModelError
from ..robotdict import format_path, parse_path

__all__ = ["get_value", "set_value", "locate", "mirror", "describe", "format_tokens"]


def format_tokens(tokens) -> str:
    """The path text of tokens, or ``(the top level)`` for none."""
    return format_path(tokens) or "(the top level)"


def describe(node) -> str:
    """What a value of a robot dict is, for messages."""
    if isinstance(node, dict):
        return f"a mapping (keys: {', '.join(map(str, node)) or 'none'})"
    if isinstance(node, list):
        return f"a list of {len(node)} items"
    return f"{node!r}"


def locate(data, path: str, *, file=None, create_scale=True):
    """(container, key) of the number a path addresses: ``container[key]`` is the number; for a
    spring's absent ``scale`` (``create_scale``) the spring's mapping and ``"scale"``.

    Each step is :func:`pkmstiff.robotdict.locate`'s (numbers match number-like mapping keys;
    aliased objects stay shared) under identification's rules: only a spring's scale may be absent. A step that fails is a ModelError
    naming the place and what is there (``file`` and ``key=path`` set)."""
    tokens = parse_path(path)
    spring_scale = create_scale and len(tokens) == 3 and tokens[0] == "springs" \
        and tokens[2] == "scale"
    node = data
    for k, tok in enumerate(tokens):
        last = k == len(tokens) - 1
        fail = _failure(node, tok, format_tokens(tokens[:k]), path, file)
        container, key = robotdict.locate(node, (tok,), create=last and spring_scale, error=fail)
        if last:
            return container, key
        node = container[key]
    raise ModelError("a parameter path must name a value", file=file, key=path)  # pragma: no cover


def _failure(node, tok, here, path, file):
    """The error maker of a step ``tok`` from ``node`` (at ``here``) that does not exist: a
    ModelError in identification's words (robotdict's message is replaced)."""
    def fail(_message=None):
        if isinstance(node, dict) and isinstance(tok, int):
            reason = f"{here} is {describe(node)}, not a list: no index [{tok}]"
        elif isinstance(node, dict):
            names = [str(n) for n in node]
            close = difflib.get_close_matches(str(tok), names, n=1)
            hint = f"; did you mean {close[0]!r}?" if close else ""
            reason = f"no key {tok!r} in {here} (keys there: {', '.join(names) or 'none'}){hint}"
        elif isinstance(node, list) and not isinstance(tok, int):
            reason = (f"{here} is a list of {len(node)} items: address an item with [i] "
                      f"(e.g. {here}[0]), not .{tok}")
        elif isinstance(node, list):
            reason = (f"index [{tok}] out of range: {here} has {len(node)} items "
                      f"(indices {-len(node)}..{len(node) - 1})")
        else:
            reason = (f"{here} is the value {node!r}, which has no "
                      f"{'index' if isinstance(tok, int) else 'key'} {format_tokens([tok])!r}")
        return ModelError(reason, file=file, key=path)
    return fail


def mirror(tokens, root, file=None):
    """The symmetric partner (row list, column index) of an off-diagonal entry [i][j] of a spring's
    ``stiffness:`` or ``compliance:`` matrix (so that the matrix stays symmetric), or None."""
    if not (len(tokens) >= 3 and tokens[-3] in ("stiffness", "compliance")
            and isinstance(tokens[-2], int) and isinstance(tokens[-1], int)
            and tokens[-2] != tokens[-1]):
        return None
    owner, mkey = locate(root, format_tokens(tokens[:-2]), file=file)
    M = owner[mkey]
    i, j = tokens[-2], tokens[-1]
    if (isinstance(M, list) and all(isinstance(r, list) and len(r) == len(M) for r in M)
            and j < len(M)):
        return M[j], i
    return None


def get_value(data, path: str) -> float:
    """The number at ``path`` in a robot file's parsed dict (angles like ``'90deg'`` in rad; a
    spring's absent ``scale`` is 1)."""
    container, key = locate(data, path)
    if isinstance(container, dict) and key not in container:
        return 1.0
    value = scalar(container[key])
    if value is None:
        raise ModelError(f"the value there is not a number but {describe(container[key])}",
                         key=path)
    return value


def set_value(data, path: str, value: float) -> None:
    """Set the number at ``path`` in place (and its symmetric partner for an off-diagonal entry of
    a spring's ``stiffness``/``compliance`` matrix). Objects shared by YAML aliases change
    everywhere they are used."""
    tokens = parse_path(path)
    container, key = locate(data, path)
    old = container.get(key, 1.0) if isinstance(container, dict) else container[key]
    if scalar(old) is None:
        raise ModelError(f"the value there is not a number but {describe(old)}", key=path)
    container[key] = float(value)
    m = mirror(tokens, data)
    if m is not None:
        m[0][m[1]] = float(value)

