"""The strict YAML reader for every file pkmstiff reads (robot files, spring files, measurements,
studies, point files).

Files are read in bounded chunks up to :data:`MAX_FILE_BYTES` (devices such as ``/dev/zero`` are
refused) and must be UTF-8 text; the loader is PyYAML's safe one (nothing in a file is executed) with
a composer that bounds nesting (:data:`MAX_DEPTH`) and alias expansion
(:data:`MAX_ALIAS_EXPANSION`), rejects repeated keys, and reads number literals beyond the float
range as markers (:class:`OutOfRange`) so that the caller can name them. libyaml's parser is used
when PyYAML has it. Errors are raised as the caller's exception type with the file named.
"""

from __future__ import annotations

import math
import os
import re
import stat
from pathlib import Path

import yaml

from ..errors import RobotFileError
from .checks import short_repr

__all__ = ["read_bytes", "read_text", "read_yaml", "OutOfRange", "literal", "MAX_FILE_BYTES",
           "MAX_DEPTH", "MAX_ALIAS_EXPANSION"]

#: the largest robot (or spring, study) file read, in bytes: a robot file is a few kB, and PyYAML
#: reads about 0.1-1 MB/s, so a larger file is a mistake (or /dev/zero), not a robot
MAX_FILE_BYTES = 64 * 2**20
#: the deepest nesting of lists and mappings in a file (a robot file needs about 10 levels)
MAX_DEPTH = 64
#: how many values YAML aliases may add to a document, counting every alias as written out in full
#: (the shipped examples add about 100; a 10,000-chain file reusing one element list, 550,000)
MAX_ALIAS_EXPANSION = 2_000_000


# -- reading files ----------------------------------------------------------------------------------
def _mib(n: int) -> str:
    return f"{n / 2**20:.1f} MiB" if n >= 2**20 else f"{n:,} bytes"


def read_bytes(path, what: str = "robot file", error=RobotFileError, *,
               limit: int | None = None) -> bytes:
    """The contents of ``path``, read in bounded chunks, at most ``limit`` bytes (default
    :data:`MAX_FILE_BYTES`).

    A file larger than ``limit``, a device (``/dev/zero`` never ends) or anything unreadable is an
    ``error`` naming the file; pipes (``<(...)``, ``/dev/stdin`` from a pipe) are read up to the
    limit."""
    path = Path(path)
    limit = MAX_FILE_BYTES if limit is None else limit
    too_big = (f"cannot read {what}: it is larger than {_mib(limit)}, the limit of pkmstiff's file "
               "reader (pkmstiff.robotfile.MAX_FILE_BYTES; robot files are a few kB)")
    try:
        with open(path, "rb") as fh:
            mode = os.fstat(fh.fileno())
            if stat.S_ISCHR(mode.st_mode) or stat.S_ISBLK(mode.st_mode):
                raise error(f"cannot read {what}: it is a device, not a file", file=str(path))
            if stat.S_ISREG(mode.st_mode) and mode.st_size > limit:
                raise error(too_big.replace("it is larger", f"it has {_mib(mode.st_size)}, more"),
                            file=str(path))
            chunks, total = [], 0
            while True:
                chunk = fh.read(min(2**20, limit + 1 - total))
                if not chunk:
                    break
                chunks.append(chunk)
                total += len(chunk)
                if total > limit:
                    raise error(too_big, file=str(path))
    except OSError as exc:
        raise error(f"cannot read {what}: {exc.strerror or exc}", file=str(path)) from None
    return b"".join(chunks)


def read_text(path, what: str = "robot file", error=RobotFileError, *,
              limit: int | None = None, hint: str | None = None) -> str:
    """The UTF-8 text of ``path`` (see :func:`read_bytes` for the limits); ``hint`` ends the
    message about a file that is not UTF-8 text (default: "a <what> is a YAML text file")."""
    data = read_bytes(path, what, error, limit=limit)
    try:
        return data.decode("utf-8")
    except UnicodeDecodeError as exc:
        line = data.count(b"\n", 0, exc.start) + 1
        hint = f"a {what} is a YAML text file" if hint is None else hint
        raise error(f"cannot read {what}: not UTF-8 text (byte {exc.start}, line {line}); {hint}",
                    file=str(path)) from None


def _line_column(text: str, index: int) -> tuple:
    line = text.count("\n", 0, index) + 1
    return line, index - (text.rfind("\n", 0, index) + 1) + 1


def _character(c: str) -> str:
    names = {"\0": "a NUL byte", "\x1b": "an escape character", "\x7f": "a DEL character"}
    code = f"U+{ord(c):04X}"
    return f"{code} ({names[c]})" if c in names else f"the control character {code}"


# -- the YAML loader --------------------------------------------------------------------------------
class _LimitError(yaml.YAMLError):
    """A limit of the reader exceeded while composing (nesting depth, alias expansion)."""

    def __init__(self, message: str, mark):
        self.message, self.problem_mark = message, mark
        super().__init__(message)


class OutOfRange(float):
    """A number literal whose magnitude is beyond the float range (an integer of more digits than
    Python converts, a ``1.0e999``): its value is +-inf, its repr the (summarised) literal, so that
    the reader can say *which* number is out of range rather than "got inf"."""

    def __new__(cls, negative: bool, text: str):
        self = super().__new__(cls, -math.inf if negative else math.inf)
        self.text = text
        return self

    def __repr__(self):
        return self.text

    __str__ = __repr__

    def __getnewargs__(self):  # copy.deepcopy and pickle (identification copies robot dicts)
        return (self < 0, self.text)


class _BoundedComposer(yaml.composer.Composer):
    """PyYAML's composer (events to nodes) bounding what a document may cost: nesting depth
    (:data:`MAX_DEPTH`), alias expansion (:data:`MAX_ALIAS_EXPANSION`) and recursive aliases."""

    def __init__(self):
        super().__init__()
        self._depth = 0
        self._values = 0  # nodes of the document so far, every alias counted as written out
        self._composed = 0  # nodes actually in the file so far
        self._expanded_size = {}  # id(anchored node) -> its size with aliases written out

    def compose_node(self, parent, index):
        # Composer.compose_node recurses once per level of nesting (the parser and the constructor
        # do not), so this bounds the recursion before it can get deep
        if self.check_event(yaml.AliasEvent):
            event = self.peek_event()
            target = self.anchors.get(event.anchor)
            if target is not None:  # an undefined alias is reported by the Composer
                size = self._expanded_size.get(id(target))
                if size is None:
                    raise _LimitError(
                        f"invalid YAML at {{at}}: alias *{event.anchor} is used inside the value of "
                        f"its own anchor &{event.anchor} (a recursive structure, which no robot "
                        "file needs)", event.start_mark)
                self._values += size
                if self._values - self._composed > MAX_ALIAS_EXPANSION:
                    raise _LimitError(
                        f"YAML aliases expand to more than {MAX_ALIAS_EXPANSION:,} values at "
                        f"{{at}} (alias *{event.anchor} alone stands for {size:,}); a robot file "
                        "reuses a few lists, it is not an alias bomb", event.start_mark)
            return super().compose_node(parent, index)
        event = self.peek_event()
        if self._depth >= MAX_DEPTH and not isinstance(event, yaml.ScalarEvent):
            raise _LimitError(
                f"lists and mappings are nested too deeply at {{at}} (more than {MAX_DEPTH} levels; "
                "a robot file needs about 10): is a bracket left open?", event.start_mark)
        anchor = event.anchor
        before = self._values
        self._values += 1
        self._composed += 1
        self._depth += 1
        try:
            node = super().compose_node(parent, index)
        finally:
            self._depth -= 1
        if anchor is not None:
            self._expanded_size[id(node)] = self._values - before
        return node


class _Constructor(yaml.constructor.SafeConstructor):
    """PyYAML's safe constructor (no tags that build Python objects) that reports a value its
    constructors cannot read (``!!float abc``, a date ``2001-02-30``, ``!!bool maybe``) as a YAML
    error at the value's line and column, not as a Python ValueError or KeyError."""

    def construct_object(self, node, deep=False):
        try:
            return super().construct_object(node, deep=deep)
        except yaml.YAMLError:
            raise
        except (ValueError, TypeError, KeyError, AttributeError, IndexError, OverflowError) as exc:
            tag = str(node.tag).rsplit(":", 1)[-1]
            what = short_repr(node.value, 60) if isinstance(node, yaml.ScalarNode) else "a value"
            detail = (f" ({' '.join(str(exc).split())[:120]})"
                      if isinstance(exc, (ValueError, OverflowError)) else "")
            raise yaml.constructor.ConstructorError(
                None, None, f"cannot read {what} as !!{tag}{detail}", node.start_mark) from None


class _Loader(yaml.reader.Reader, yaml.scanner.Scanner, yaml.parser.Parser, _BoundedComposer,
              _Constructor, yaml.resolver.Resolver):
    """The safe loader with the bounded composer, that also rejects repeated keys, which plain
    YAML silently resolves by keeping the last one, and reads integers too long for Python to
    convert, or floats that overflow, as out-of-range markers."""

    def __init__(self, stream):
        yaml.reader.Reader.__init__(self, stream)
        yaml.scanner.Scanner.__init__(self)
        yaml.parser.Parser.__init__(self)
        _BoundedComposer.__init__(self)
        _Constructor.__init__(self)
        yaml.resolver.Resolver.__init__(self)


def _construct_mapping(loader, node, deep=False):
    seen = {}
    for key_node, _ in node.value:
        if key_node.tag == "tag:yaml.org,2002:merge":
            continue  # keys merged in with <<: *anchor may be overridden; only explicit keys count
        key = loader.construct_object(key_node, deep=deep)
        try:
            first = seen.setdefault(key, key_node)
        except TypeError:
            continue  # unhashable key: construct_mapping reports it
        if first is not key_node:
            raise yaml.constructor.ConstructorError(
                None, None, f"key {short_repr(key, 60)} appears twice (first at line "
                            f"{first.start_mark.line + 1})", key_node.start_mark)
    return yaml.constructor.SafeConstructor.construct_mapping(loader, node, deep=deep)


def literal(text: str) -> str:
    text = text.strip()
    return text if len(text) <= 40 else f"{text[:20]}...{text[-10:]} ({len(text)} characters)"


_DECIMAL = re.compile(r"[-+]?[1-9][0-9_]*")
_BASE60 = re.compile(r"[-+]?[1-9][0-9_]*(?::[0-5]?[0-9])+")
#: decimal digits that Python's int() converts by default (sys.get_int_max_str_digits); more is
#: far beyond the float range (309 digits) anyway, and int() is quadratic in the digits
_INT_DIGITS = 4300


def _construct_int(loader, node):
    text = loader.construct_scalar(node)
    if len(text) > 300:
        negative = text.lstrip().startswith("-")
        if _BASE60.fullmatch(text):  # YAML 1.1 "1:30:00": each part multiplies by 60 (quadratic)
            return OutOfRange(negative, f"<base-60 integer of {len(text)} characters>")
        digits = sum(c.isdigit() for c in text)
        if _DECIMAL.fullmatch(text) and digits > _INT_DIGITS:
            return OutOfRange(negative, f"<integer of {digits} digits>")
    return yaml.constructor.SafeConstructor.construct_yaml_int(loader, node)


def _construct_float(loader, node):
    value = yaml.constructor.SafeConstructor.construct_yaml_float(loader, node)
    if math.isinf(value) and ".inf" not in node.value.lower():
        return OutOfRange(value < 0, literal(node.value))  # e.g. 1.0e999: overflows, not .inf
    return value


_Constructor.add_constructor(yaml.resolver.BaseResolver.DEFAULT_MAPPING_TAG, _construct_mapping)
_Constructor.add_constructor("tag:yaml.org,2002:int", _construct_int)
_Constructor.add_constructor("tag:yaml.org,2002:float", _construct_float)

try:  # libyaml's parser (C), when PyYAML was built with it: 3-4x faster on large files
    from yaml._yaml import CParser as _CParser
except ImportError:  # pragma: no cover - PyYAML without libyaml
    _CParser = None

if _CParser is not None:
    class _FastLoader(_BoundedComposer, _CParser, _Constructor, yaml.resolver.Resolver):
        """:class:`_Loader` with libyaml's parser producing the events; composing (with its
        bounds) and constructing stay the same Python code."""

        def __init__(self, stream):
            _CParser.__init__(self, stream)
            _BoundedComposer.__init__(self)
            _Constructor.__init__(self)
            yaml.resolver.Resolver.__init__(self)

    _LOADER = _FastLoader
else:  # pragma: no cover
    _LOADER = _Loader


# characters YAML does not allow in a file (control characters but tab, LF, CR, NEL), as PyYAML's
# reader checks them; found first, to say where in words rather than as a character offset
_NON_PRINTABLE = yaml.reader.Reader.NON_PRINTABLE


def read_yaml(path, what: str = "robot file", error=RobotFileError):
    """The parsed YAML of a file, with the robot-file reader's safe loader (nothing in the file is
    executed, repeated keys are errors); YAML aliases stay shared objects. ``error`` is the
    exception type raised (with the file named) when the file cannot be read or parsed. The file
    is read in bounded chunks up to :data:`MAX_FILE_BYTES`; nesting and alias expansion are
    bounded (:data:`MAX_DEPTH`, :data:`MAX_ALIAS_EXPANSION`)."""
    path = Path(path)
    text = read_text(path, what, error)
    bad = _NON_PRINTABLE.search(text)
    if bad:
        line, column = _line_column(text, bad.start())
        raise error(f"invalid YAML at line {line}, column {column}: {_character(bad.group()[0])} "
                    f"is not allowed in a YAML file (is it a binary file?)", file=str(path))
    try:
        return yaml.load(text, Loader=_LOADER)
    except _LimitError as exc:
        mark = exc.problem_mark
        raise error(exc.message.replace("{at}", f"line {mark.line + 1}, column {mark.column + 1}"),
                    file=str(path)) from None
    except yaml.YAMLError as exc:
        raise error(_yaml_message(exc, text), file=str(path)) from None
    except RecursionError:  # not reached with the depth limit; a last line of defence
        raise error(f"the {what} is nested too deeply to read", file=str(path)) from None


def _yaml_message(exc: yaml.YAMLError, text: str) -> str:
    """One line: ``invalid YAML at line L, column C: <problem> (<context> at line ...)``."""
    if isinstance(exc, yaml.reader.ReaderError):  # a character the reader refuses (offset only)
        line, column = _line_column(text, exc.position)
        return (f"invalid YAML at line {line}, column {column}: "
                + (f"{_character(chr(exc.character))} is not allowed in a YAML file"
                   if isinstance(exc.character, int) else " ".join(str(exc.reason).split())))
    mark = getattr(exc, "problem_mark", None)
    at = f" at line {mark.line + 1}, column {mark.column + 1}" if mark is not None else ""
    problem = str(getattr(exc, "problem", None) or exc)
    if "maximum nesting depth" in problem:
        # libyaml's own limit (1,000 levels, PyYAML >= 6.0.5 wheels): its scanner runs ahead of
        # the bounded composer on flow collections, so it can speak first; same meaning as ours
        return (f"lists and mappings are nested too deeply{at} (more than {MAX_DEPTH} levels; a "
                "robot file needs about 10): is a bracket left open?")
    context, cmark = getattr(exc, "context", None), getattr(exc, "context_mark", None)
    where = f" at line {cmark.line + 1}, column {cmark.column + 1}" if cmark is not None else ""
    if isinstance(exc, yaml.composer.ComposerError) and context:
        # "found duplicate anchor 'a'; first occurrence" + "second occurrence",
        # "expected a single document in the stream" + "but found another document"
        problem = f"{context}{where}, {problem} here"
    elif context:
        problem += f" ({context}{where if cmark is not None and cmark.line != mark.line else ''})"
    if mark is not None and "cannot start any token" in problem:
        lines = text.split("\n", mark.line + 1)
        row = lines[mark.line] if mark.line < len(lines) else ""
        if row[mark.column:mark.column + 1] == "\t":
            problem += "; it is a tab, and YAML indents with spaces only"
    return f"invalid YAML{at}: {' '.join(problem.split())}"
