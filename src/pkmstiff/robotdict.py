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

The one editor of such dicts: :func:`lookup` (the value at a path), :func:`assign` (set it, in
place) and :func:`locate` (the container and key of the path's last step, for callers that edit
more than one value there). Their rules, for every command:

- **Negative list indices count from the end**, as in Python: ``[-1]`` is the last item; an index
  ``i`` of a list of ``n`` items must satisfy ``-n <= i < n``. :func:`canonical` gives the tokens
  with every index made non-negative (to tell whether two paths name the same place).
- Every step but the last must exist. The last step of :func:`assign` may be a new (string) key
  of a mapping (an optional key the file leaves out, which the robot reader then validates); a
  list index must exist (nothing is appended). :func:`lookup` of a missing last key returns its
  ``default`` when one is given.
- A mapping whose keys are numbers (YAML ``{1: ...}``) is addressed by ``m[1]`` or ``m.1``.
- Objects shared by YAML aliases (``&chain`` ... ``*chain``) stay shared, so one assignment changes
  every place that aliases them.
- A path that does not lead to a value raises ``error(message)``: by default
  :class:`~pkmstiff.errors.ParameterPathError` (a ``ValueError`` too) with ``path`` set to the path
  text; pass ``error=`` (an exception type or any callable taking the message and returning the
  exception) to raise your own type, e.g. ``lambda m: ModelError(m, file=f)``. The message starts
  with ``parameter path 'P':``, names the failing step (the part of the path before it) and what is
  there, e.g. ``parameter path 'springs.lge.scale': springs has no key 'lge' (did you mean 'leg'?);
  its keys: foot, leg`` or ``parameter path 'chains[7].base': chains has 3 items, no [7] (out of
  range: indices -3..2)``. Tokens given as a string are parsed by :func:`parse_path` first (whose
  :class:`~pkmstiff.errors.ModelError` then propagates).
"""

from __future__ import annotations

import difflib
import re

from ._util.checks import short_repr
from .errors import ModelError, ParameterPathError

__all__ = ["parse_path", "format_path", "lookup", "assign", "locate", "canonical",
           "perturb_geometry"]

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


# -- the editor -----------------------------------------------------------------------------------
_MISSING = object()


def _tokens_and_text(tokens) -> tuple:
    """(tokens, the path's text for messages): a string is parsed (and is its own text)."""
    if isinstance(tokens, str):
        return parse_path(tokens), tokens.strip()
    tokens = tuple(tokens)
    if not tokens:
        raise ModelError("a parameter path must name a value, got no step")
    return tokens, format_path(tokens)


def _raiser(error, text):
    """``fail(message) -> exception`` of the ``error`` argument (see the module docstring)."""
    if error is None:
        return lambda message: ParameterPathError(message, path=text)
    return error


def _type_name(node) -> str:
    """'mapping', 'list' or the Python type name of a parsed YAML value."""
    return {dict: "mapping", list: "list"}.get(type(node), type(node).__name__)


def _mapping_key(node: dict, t):
    """The key of mapping ``node`` that token ``t`` names (numbers match number-like keys), or
    ``_MISSING``."""
    if t in node:
        return t
    if isinstance(t, int) and str(t) in node:
        return str(t)
    if isinstance(t, str) and re.fullmatch(r"-?\d+", t) and int(t) in node:
        return int(t)
    return _MISSING


def _step(node, t, before, text, fail, *, last, create):
    """(container, key) of token ``t`` in ``node`` (``before`` the tokens leading to ``node``);
    ``fail(message)`` builds the exception of a step that does not exist."""
    at = format_path(before) or "the top level"
    head = f"parameter path {text!r}: "
    if isinstance(node, dict):
        key = _mapping_key(node, t)
        if key is not _MISSING or (last and create and isinstance(t, str)):
            return node, (t if key is _MISSING else key)
        keys = sorted(str(k) for k in node)
        close = difflib.get_close_matches(str(t), keys, n=1)
        hint = f" (did you mean {close[0]!r}?)" if close else ""
        listed = f"; its keys: {', '.join(keys) or '(none)'}"
        if isinstance(t, int):
            raise fail(f"{head}{at} is a mapping, not a list, so it has no index [{t}]{listed}")
        raise fail(f"{head}{at} has no key {t!r}{hint}{listed}")
    if isinstance(node, list):
        if not isinstance(t, int):
            raise fail(f"{head}{at} is a list of {len(node)} items, not a mapping, so it has no "
                       f"key {t!r}; address an item with [i] (e.g. {at}[0])")
        if not -len(node) <= t < len(node):
            span = f"indices {-len(node)}..{len(node) - 1}" if node else "it is empty"
            raise fail(f"{head}{at} has {len(node)} items, no [{t}] (out of range: {span})")
        return node, t
    if isinstance(t, int):
        raise fail(f"{head}{at} is a {_type_name(node)} ({short_repr(node, 60)}), not a list, so it has no "
                   f"index [{t}]")
    raise fail(f"{head}{at} is a {_type_name(node)}, not a mapping, so it has no key {t!r}")


def locate(data, tokens, *, create: bool = False, error=None):
    """``(container, key)`` of the last step of a path in ``data``: ``container[key]`` is the value.

    ``tokens`` : the tuple of :func:`parse_path` (or a path string). With ``create``, the last step
    may be a key its mapping does not have yet (``key`` is then that token). ``error`` : see the
    module docstring (default :class:`~pkmstiff.errors.ParameterPathError`). The key returned is the
    one stored (a negative index stays negative; see :func:`canonical`)."""
    tokens, text = _tokens_and_text(tokens)
    fail = _raiser(error, text)
    node = data
    for i, t in enumerate(tokens):
        last = i == len(tokens) - 1
        container, key = _step(node, t, tokens[:i], text, fail, last=last, create=create)
        if last:
            return container, key
        node = container[key]
    raise AssertionError("unreachable")  # pragma: no cover


def lookup(data, tokens, *, default=_MISSING, error=None):
    """The value at a path of ``data`` (a parsed robot file or study: dicts and lists).

    ``tokens`` : the tuple of :func:`parse_path` (or a path string). ``default`` : returned when
    the last step is a key its mapping does not have (without it, that is an error too).
    Raises ``error(message)`` (default :class:`~pkmstiff.errors.ParameterPathError`) naming the path
    and the failing step."""
    container, key = locate(data, tokens, create=default is not _MISSING, error=error)
    if isinstance(container, dict) and key not in container:
        return default
    return container[key]


def assign(data, tokens, value, *, create: bool = True, error=None):
    """Set the value at a path of ``data`` in place, and return ``data``.

    Every step but the last must exist; the last may be a new key of a mapping (unless ``create``
    is False), never a new list item. ``value`` is stored as given (not copied). Raises
    ``error(message)`` (default :class:`~pkmstiff.errors.ParameterPathError`) naming the path and
    the failing step."""
    container, key = locate(data, tokens, create=create, error=error)
    container[key] = value
    return data


def canonical(data, tokens, *, error=None) -> tuple:
    """The tokens of a path as they address ``data``: negative list indices made non-negative and
    mapping keys as stored (``m[1]`` of a mapping with key ``1``). Every step must exist."""
    tokens, text = _tokens_and_text(tokens)
    fail = _raiser(error, text)
    node, out = data, []
    for i, t in enumerate(tokens):
        container, key = _step(node, t, tokens[:i], text, fail, last=False, create=False)
        if isinstance(container, list) and key < 0:
            key += len(container)
        out.append(key)
        node = container[key]
    return tuple(out)


# -- geometric errors for tolerance studies ----------------------------------------------------------

def perturb_geometry(data: dict, *, translation=0.0, rotation=0.0, seed=None, given=None) -> dict:
    """A copy of a parsed robot file (``data``, from :func:`pkmstiff.robotfile.read_robot_dict`)
    whose ``fixed`` transforms are off by small errors, for tolerance studies: each ``fixed``
    element of each chain is followed by the transform ``[{tx: dx}, {ty: dy}, {tz: dz}, {rx: a},
    {ry: b}, {rz: c}]`` (in the frame it leads to), with

    - ``given``: ``{(chain index, element index): [dx, dy, dz, a, b, c]}`` (length unit, rad) for
      the elements named, and for every other ``fixed`` element
    - random errors, uniform in +-``translation`` (length unit) and +-``rotation`` (rad) on each
      axis, drawn from ``numpy.random.default_rng(seed)`` in chain and element order (the same
      seed, the same robot).

    Chains that share their element list by a YAML alias (``*chain``) get their own copies, each
    with its own errors (real parts are not off by the same amounts). The result loads with
    :func:`pkmstiff.robotfile.robot_from_dict`; with prescribed actuator values an
    overconstrained robot built from it is assembled elastically (``robot.posture(actuated=q)``).
    In a sweep, one robot per seed: ``[robot_from_dict(perturb_geometry(data, translation=0.01,
    seed=s)) for s in range(100)]``.
    """
    import copy

    import numpy as np

    out = copy.deepcopy(data)
    rng = np.random.default_rng(seed)
    given = dict(given or {})
    tol = np.array([float(translation)] * 3 + [float(rotation)] * 3)
    if not np.isfinite(tol).all() or (tol < 0).any():
        raise ModelError(f"perturb_geometry: translation and rotation are tolerances >= 0, got "
                         f"{translation!r}, {rotation!r}")
    for i, chain in enumerate(out.get("chains") or []):
        elements = copy.deepcopy(chain.get("elements") or [])    # an alias gets its own copy
        for j, element in enumerate(elements):
            if not isinstance(element, dict) or "fixed" not in element:
                continue
            if (i, j) in given:
                err = np.asarray(given.pop((i, j)), dtype=float)
                if err.shape != (6,) or not np.isfinite(err).all():
                    raise ModelError(f"perturb_geometry: the error of chains[{i}].elements[{j}] "
                                     "must be six finite numbers [dx, dy, dz, rx, ry, rz]")
            else:
                err = rng.uniform(-1.0, 1.0, 6) * tol
            fixed = element["fixed"]
            parts = fixed if isinstance(fixed, list) else [fixed]
            element["fixed"] = list(parts) + [{a: float(v)} for a, v in
                                              zip(("tx", "ty", "tz", "rx", "ry", "rz"), err)]
        chain["elements"] = elements
    if given:
        (i, j), _ = next(iter(given.items()))
        raise ModelError(f"perturb_geometry: chains[{i}].elements[{j}] is no fixed element")
    return out
