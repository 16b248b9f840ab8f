"""One hardened YAML reader for every file prs3opt reads.

Configuration files are small, written by people, and may come from anyone. This reader
accepts plain YAML and refuses, as a one-line :class:`~prs3opt.exceptions.ConfigError`
naming the file and the line, everything that is either a mistake or an attack:

* files larger than :data:`MAX_FILE_BYTES`, folders, devices and names longer than the
  file system allows (:func:`check_path`);
* bytes that are not UTF-8 (the message gives the byte offset);
* duplicate keys (both line numbers) and keys that are not text (``<<`` is a plain key:
  YAML 1.1's merge keys are not read);
* anchors and aliases (``&a``, ``*a``): a config never needs them, and refusing them at the
  first one answers an alias bomb at once;
* nesting deeper than :data:`MAX_DEPTH` (answered before Python's recursion limit);
* explicit tags other than the plain ones (``!!python/...``, ``!!binary``, ``!!timestamp``,
  ``!!set``, ...).

Scalars are resolved by the YAML 1.2 core schema, not PyYAML's YAML 1.1 one, so numbers mean
numbers and words mean words: ``1e3`` is the number 1000 (YAML 1.1: a text), ``010`` is ten
(YAML 1.1: eight), ``1:30`` is a text (YAML 1.1: ninety), ``yes``, ``no``, ``on`` and ``off``
are texts (YAML 1.1: booleans); only ``true`` and ``false`` are booleans. ``.inf`` and ``.nan``
are read as numbers and refused by the models, which want finite numbers.
"""

from __future__ import annotations

import math
import os
import re
from pathlib import Path
from typing import Any

import yaml
from yaml.composer import Composer
from yaml.constructor import ConstructorError, SafeConstructor
from yaml.events import AliasEvent
from yaml.nodes import MappingNode, ScalarNode
from yaml.parser import Parser
from yaml.reader import Reader
from yaml.resolver import BaseResolver
from yaml.scanner import Scanner

from prs3opt.exceptions import ConfigError

__all__ = [
    "MAX_FILE_BYTES",
    "MAX_DEPTH",
    "MAX_NAME_BYTES",
    "MAX_PATH_BYTES",
    "check_path",
    "load_yaml_text",
    "load_yaml_file",
]

#: Largest configuration file read, bytes (the shipped ones are under 3 kB).
MAX_FILE_BYTES = 1_000_000
#: Deepest nesting of mappings and lists (the deepest shipped file nests 5 levels).
MAX_DEPTH = 50
#: Longest file or folder name, bytes (the limit of common file systems).
MAX_NAME_BYTES = 255
#: Longest path, bytes (Linux's PATH_MAX).
MAX_PATH_BYTES = 4096

_STR, _INT, _FLOAT = ("tag:yaml.org,2002:str", "tag:yaml.org,2002:int",
                      "tag:yaml.org,2002:float")
_BOOL, _NULL = "tag:yaml.org,2002:bool", "tag:yaml.org,2002:null"
_SEQ, _MAP = "tag:yaml.org,2002:seq", "tag:yaml.org,2002:map"

_INT_DEC = re.compile(r"^[-+]?[0-9]+$")
_INT_OCT = re.compile(r"^0o[0-7]+$")
_INT_HEX = re.compile(r"^0x[0-9a-fA-F]+$")
_FLOAT_RE = re.compile(r"^[-+]?(?:\.[0-9]+|[0-9]+(?:\.[0-9]*)?)(?:[eE][-+]?[0-9]+)?$")
_INF_RE = re.compile(r"^[-+]?\.(?:inf|Inf|INF)$")
_NAN_RE = re.compile(r"^\.(?:nan|NaN|NAN)$")


class _Problem(yaml.YAMLError):
    """A refusal found while reading, with the position in the file."""

    def __init__(self, message: str, mark: Any = None) -> None:
        super().__init__(message)
        self.message, self.mark = message, mark


class _Resolver(BaseResolver):
    """The YAML 1.2 core schema's implicit types (and nothing of YAML 1.1's)."""


_Resolver.add_implicit_resolver(
    _BOOL, re.compile(r"^(?:true|True|TRUE|false|False|FALSE)$"), list("tTfF"))
_Resolver.add_implicit_resolver(
    _INT, re.compile(r"^(?:[-+]?[0-9]+|0o[0-7]+|0x[0-9a-fA-F]+)$"), list("-+0123456789"))
_Resolver.add_implicit_resolver(
    _FLOAT, re.compile(r"^(?:[-+]?(?:\.[0-9]+|[0-9]+(?:\.[0-9]*)?)(?:[eE][-+]?[0-9]+)?"
                       r"|[-+]?\.(?:inf|Inf|INF)|\.(?:nan|NaN|NAN))$"),
    list("-+0123456789."))
_Resolver.add_implicit_resolver(
    _NULL, re.compile(r"^(?:~|null|Null|NULL|)$"), ["~", "n", "N", ""])


class _Composer(Composer):
    """Composes nodes without anchors or aliases, to a bounded depth."""

    def compose_node(self, parent: Any, index: Any) -> Any:
        event = self.peek_event()
        if self.check_event(AliasEvent):
            raise _Problem(f"aliases (*{event.anchor}) are not allowed in configuration files",
                           event.start_mark)
        if getattr(event, "anchor", None) is not None:
            raise _Problem(f"anchors (&{event.anchor}) are not allowed in configuration files",
                           event.start_mark)
        self._depth = getattr(self, "_depth", 0) + 1
        if self._depth > MAX_DEPTH:
            raise _Problem(f"nested deeper than {MAX_DEPTH} levels", event.start_mark)
        try:
            return super().compose_node(parent, index)
        finally:
            self._depth -= 1


class _Constructor(SafeConstructor):
    """Plain values only; duplicate keys refused; YAML 1.2 numbers."""

    def construct_mapping(self, node: Any, deep: bool = False) -> dict[str, Any]:
        if not isinstance(node, MappingNode):
            raise _Problem(f"expected a mapping, found a {node.id}", node.start_mark)
        first: dict[str, int] = {}
        out: dict[str, Any] = {}
        for key_node, value_node in node.value:
            key = self.construct_object(key_node, deep=True)
            if not isinstance(key, str):
                raise _Problem(f"the key {key!r} is not a text: write a name", key_node.start_mark)
            line = key_node.start_mark.line + 1
            if key in first:
                raise _Problem(f"duplicate key {key!r} at line {line}, first given at line"
                               f" {first[key]}: give each key once", key_node.start_mark)
            first[key] = line
            out[key] = self.construct_object(value_node, deep=deep)
        return out

    def construct_yaml_int(self, node: ScalarNode) -> int:
        text = self.construct_scalar(node)
        if _INT_DEC.match(text):
            return int(text, 10)
        if _INT_OCT.match(text):
            return int(text[2:], 8)
        if _INT_HEX.match(text):
            return int(text[2:], 16)
        raise _Problem(f"{text!r} is not an integer", node.start_mark)

    def construct_yaml_float(self, node: ScalarNode) -> float:
        text = self.construct_scalar(node)
        if _INF_RE.match(text):
            return -math.inf if text.startswith("-") else math.inf
        if _NAN_RE.match(text):
            return math.nan
        if _FLOAT_RE.match(text) or _INT_DEC.match(text):
            return float(text)
        raise _Problem(f"{text!r} is not a number", node.start_mark)

    def refuse_tag(self, node: Any) -> Any:
        raise _Problem(f"the tag {node.tag!r} is not allowed in configuration files",
                       node.start_mark)


_Constructor.yaml_constructors = {
    _NULL: SafeConstructor.construct_yaml_null,
    _BOOL: SafeConstructor.construct_yaml_bool,
    _INT: _Constructor.construct_yaml_int,
    _FLOAT: _Constructor.construct_yaml_float,
    _STR: SafeConstructor.construct_yaml_str,
    _SEQ: SafeConstructor.construct_yaml_seq,
    _MAP: SafeConstructor.construct_yaml_map,
    None: _Constructor.refuse_tag,
}
_Constructor.yaml_multi_constructors = {}


class _Loader(Reader, Scanner, Parser, _Composer, _Constructor, _Resolver):
    """PyYAML's pure-Python pipeline with the pieces above."""

    def __init__(self, stream: str) -> None:
        Reader.__init__(self, stream)
        Scanner.__init__(self)
        Parser.__init__(self)
        _Composer.__init__(self)
        _Constructor.__init__(self)
        _Resolver.__init__(self)


def load_yaml_text(text: str, source: str) -> Any:
    """Parse YAML text with the rules of this module.

    Parameters
    ----------
    text : str
        The YAML document.
    source : str
        Where it comes from (a file name, ``--limit``), for the error message.

    Raises
    ------
    ConfigError
        One line: ``source: not valid YAML (line L, column C): what``.
    """
    loader = None
    try:
        loader = _Loader(text)
        return loader.get_single_data()
    except _Problem as exc:
        raise ConfigError(f"{source}: {_at(exc.mark)}{exc.message}") from None
    except ConstructorError as exc:
        raise ConfigError(f"{source}: {_at(exc.problem_mark)}{exc.problem}") from None
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        what = getattr(exc, "problem", None) or str(exc).splitlines()[0]
        if isinstance(exc, yaml.reader.ReaderError):
            what = f"character #x{exc.character:04x} is not allowed (position {exc.position})"
        raise ConfigError(f"{source}: not valid YAML{_at(mark, ' at ')}{what}") from None
    except RecursionError:  # cannot happen below MAX_DEPTH; a safety net all the same
        raise ConfigError(f"{source}: nested too deeply") from None
    finally:
        if loader is not None:
            loader.dispose()


def _at(mark: Any, lead: str = "") -> str:
    if mark is None:
        return ": " if lead else ""
    return f"{lead}line {mark.line + 1}, column {mark.column + 1}: "


def check_path(path: str | Path, what: str = "file") -> Path:
    """Refuse a path the file system cannot hold: too long a name or path, a NUL byte.

    Raises
    ------
    ConfigError
        Naming the path (shortened) and the limit.
    """
    text = os.fspath(path)
    shown = _shorten(text)
    if "\x00" in text:
        raise ConfigError(f"{shown}: a {what} name cannot contain a NUL byte")
    raw = os.fsencode(text)
    if len(raw) > MAX_PATH_BYTES:
        raise ConfigError(f"{shown}: path too long ({len(raw)} bytes; at most"
                          f" {MAX_PATH_BYTES})")
    for part in Path(text).parts:
        n = len(os.fsencode(part))
        if n > MAX_NAME_BYTES:
            raise ConfigError(f"{shown}: {what} name too long ({n} bytes in one name; at most"
                              f" {MAX_NAME_BYTES})")
    return Path(text)


def _shorten(text: str) -> str:
    return text if len(text) <= 120 else f"{text[:60]}...{text[-40:]} ({len(text)} characters)"


def load_yaml_file(path: str | Path) -> Any:
    """Read and parse a YAML file with the rules of this module.

    Raises
    ------
    ConfigError
        A path too long, not a regular file, unreadable, too large, not UTF-8 or not valid
        YAML; one line naming the file.
    """
    p = check_path(path)
    try:
        info = p.stat()
    except FileNotFoundError:
        raise ConfigError(f"{p}: file not found") from None
    except OSError as exc:
        raise ConfigError(f"{p}: cannot read: {exc.strerror}") from None
    import stat

    if stat.S_ISDIR(info.st_mode):
        raise ConfigError(f"{p}: is a folder, not a file")
    if not stat.S_ISREG(info.st_mode):
        raise ConfigError(f"{p}: not a regular file")
    if info.st_size > MAX_FILE_BYTES:
        raise ConfigError(f"{p}: file too large ({info.st_size} bytes; a configuration file"
                          f" has at most {MAX_FILE_BYTES})")
    try:
        with p.open("rb") as fh:
            raw = fh.read(MAX_FILE_BYTES + 1)
    except OSError as exc:
        raise ConfigError(f"{p}: cannot read: {exc.strerror}") from None
    if len(raw) > MAX_FILE_BYTES:
        raise ConfigError(f"{p}: file too large (more than {MAX_FILE_BYTES} bytes)")
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError as exc:
        line = raw[: exc.start].count(b"\n") + 1
        raise ConfigError(f"{p}: not UTF-8 text: byte 0x{raw[exc.start]:02x} at byte offset"
                          f" {exc.start} (line {line}); save the file as UTF-8") from None
    return load_yaml_text(text.removeprefix("\ufeff"), str(p))
