"""Validation errors in the file's words: one line, the key path as written, the value in the
file's unit, and a "did you mean" for a misspelt key.

:func:`format_validation_error` turns a pydantic ``ValidationError`` into that line;
:func:`validate_model` validates a mapping and raises the line as a
:class:`~prs3opt.exceptions.ConfigError`. Every loader of prs3opt (robot, patient, exercise,
session, programme, command-line options) goes through them, so every file speaks the same
way::

    s.yaml: items[0].plantarflexion_deg: Input should be less than or equal to 90 deg
    (got 120 deg)
    ex.yaml: reference.perid: unknown key; did you mean 'period'?
"""

from __future__ import annotations

import difflib
import types
from collections.abc import Mapping, Sequence
from typing import Annotated, Any, Union, get_args, get_origin

from pydantic import BaseModel, ValidationError

from prs3opt.exceptions import ConfigError

__all__ = ["format_validation_error", "validate_model", "validate_value", "key_path"]

#: pydantic's bound errors: error type -> (context key, words).
_BOUNDS = {
    "greater_than": ("gt", "greater than"),
    "greater_than_equal": ("ge", "greater than or equal to"),
    "less_than": ("lt", "less than"),
    "less_than_equal": ("le", "less than or equal to"),
}
#: Fields every model has that a file never sets.
_HIDDEN = {"source"}


def key_path(path: Sequence[str | int]) -> str:
    """``items[0].speed`` from ``["items", 0, "speed"]``."""
    out = ""
    for p in path:
        out += f"[{p}]" if isinstance(p, int) else (f".{p}" if out else str(p))
    return out


def _data_path(loc: Sequence[str | int], data: Any, etype: str) -> list[str | int]:
    """The error's location as keys of the file: pydantic's union tags left out."""
    if data is None:
        return [x for x in loc if isinstance(x, int) or not _looks_like_tag(x)]
    node, out = data, []
    for i, el in enumerate(loc):
        last = i == len(loc) - 1
        if isinstance(node, Mapping) and isinstance(el, str) and el in node:
            out.append(el)
            node = node[el]
        elif (isinstance(node, list | tuple) and isinstance(el, int)
              and 0 <= el < len(node)):
            out.append(el)
            node = node[el]
        elif last and etype == "missing" and isinstance(el, str):
            out.append(el)
    return out


def _tags(model: Any, data: Any, path: Sequence[str | int]) -> list[str]:
    """The ``type:`` values a discriminated union at ``path`` takes."""
    tp, node = model, data
    for key in path:
        tp = _child(tp, key, node)
        if tp is None:
            return []
        try:
            node = node[key]
        except (KeyError, IndexError, TypeError):
            node = None
    while get_origin(tp) is Annotated:
        tp = get_args(tp)[0]
    out = []
    for member in get_args(tp):
        f = getattr(member, "model_fields", {}).get("type")
        if f is not None and isinstance(f.default, str):
            out.append(f.default)
    return out


def _looks_like_tag(el: str) -> bool:
    return ("[" in el or "-" in el or el in ("str", "int", "float", "bool", "dict", "list",
                                              "tuple", "none"))


def _unwrap(tp: Any, node: Any) -> Any:
    """The member of a (possibly annotated, possibly union) type that fits ``node``."""
    while True:
        origin = get_origin(tp)
        if origin is Annotated:
            tp = get_args(tp)[0]
            continue
        if origin in (Union, types.UnionType):
            members = [a for a in get_args(tp) if a is not type(None)]
            models = [m for m in (_unwrap(a, node) for a in members)
                      if isinstance(m, type) and issubclass(m, BaseModel)]
            if isinstance(node, Mapping) and models:
                tag = node.get("type")
                for m in models:
                    f = m.model_fields.get("type")
                    if f is not None and f.default == tag:
                        return m
                return models[0]
            seqs = [a for a in members if get_origin(a) in (list, tuple)]
            tp = seqs[0] if isinstance(node, list) and seqs else members[0]
            continue
        return tp


def _child(tp: Any, key: str | int, node: Any) -> Any:
    tp = _unwrap(tp, node)
    if isinstance(tp, type) and issubclass(tp, BaseModel):
        for name, f in tp.model_fields.items():
            if key in (name, f.alias):
                return f.annotation
        return None
    origin, args = get_origin(tp), get_args(tp)
    if origin is list and args:
        return args[0]
    if origin is tuple and args:
        if len(args) == 2 and args[1] is Ellipsis:
            return args[0]
        return args[key] if isinstance(key, int) and key < len(args) else None
    if origin is dict and len(args) == 2:
        return args[1]
    return None


def _model_at(model: Any, data: Any, path: Sequence[str | int]) -> Any:
    tp, node = model, data
    for key in path:
        tp = _child(tp, key, node)
        if tp is None:
            return None
        try:
            node = node[key]
        except (KeyError, IndexError, TypeError):
            node = None
    tp = _unwrap(tp, node)
    return tp if isinstance(tp, type) and issubclass(tp, BaseModel) else None


def _keys_of(model: type[BaseModel], units: bool) -> list[str]:
    from prs3opt.units import file_keys

    keys: list[str] = []
    for name, f in model.model_fields.items():
        if name in _HIDDEN:
            continue
        shown = f.alias or name
        keys += list(file_keys(shown)) if units else [shown]
    return keys


def _suggest(key: str, model: Any, data: Any, parent: Sequence[str | int], units: bool) -> str:
    m = _model_at(model, data, parent) if model is not None else None
    if m is None:
        return ""
    allowed = _keys_of(m, units)
    close = difflib.get_close_matches(key, allowed, n=1, cutoff=0.6)
    if close:
        return f"; did you mean {close[0]!r}?"
    shown = sorted(allowed)
    return f"; allowed: {', '.join(shown)}" if len(shown) <= 20 else ""


def _short(value: Any) -> str:
    text = repr(value)
    return text if len(text) <= 80 else text[:77] + "..."


def _renamed_at(path: list[str | int], renamed: Mapping[str, tuple[str, float, str]]
                ) -> tuple[str | None, float, str]:
    dotted = ".".join(str(p) for p in path)
    if dotted in renamed:
        return renamed[dotted]
    if path and isinstance(path[-1], int):
        parent = ".".join(str(p) for p in path[:-1])
        if parent in renamed:
            shown, factor, unit = renamed[parent]
            return f"{shown}[{path[-1]}]", factor, unit
    return None, 1.0, ""


def _message(err: Mapping[str, Any], factor: float, unit: str) -> str:
    etype, ctx = err["type"], err.get("ctx") or {}
    if etype in _BOUNDS and isinstance(ctx.get(_BOUNDS[etype][0]), int | float):
        key, words = _BOUNDS[etype]
        return f"Input should be {words} {float(ctx[key]) / factor:.6g} {unit}".rstrip()
    return str(err["msg"]).removeprefix("Value error, ")


def format_validation_error(exc: ValidationError, file: str, prefix: str = "",
                            renamed: Mapping[str, tuple[str, float, str]] | None = None, *,
                            data: Any = None, model: Any = None, units: bool = False) -> str:
    """One line for all the errors of a validation: file, key path, what, the value given.

    Parameters
    ----------
    exc : pydantic.ValidationError
        The errors.
    file : str
        The file (or ``command line``), first on the line.
    prefix : str
        Key path of the validated data inside the file (``"items[0].exercise."``).
    renamed : dict, optional
        From :func:`prs3opt.units.to_si`: SI key path -> (key path as written, factor to SI,
        the file's unit). Errors then name the key as written and give values and bounds in
        the file's unit.
    data : mapping, optional
        The validated data: pydantic's union tags are left out of the key paths, and the
        models along the path give the "did you mean" of an unknown key.
    model : type, optional
        The validated model (for "did you mean").
    units : bool
        The file is one of those whose angles carry units in their keys (suggestions then
        carry the suffix: ``speed_deg_s``).

    Returns
    -------
    str
        ``file: key.path: what (got value)``, the errors at one key merged and at most five
        keys named.
    """
    renamed = renamed or {}
    found: dict[str, list[str]] = {}
    got: dict[str, str] = {}
    tail: dict[str, str] = {}
    whole: list[str] = []
    for err in exc.errors(include_url=False):
        path = _data_path(err["loc"], data, err["type"])
        shown, factor, unit = _renamed_at(path, renamed)
        if shown is None:
            shown = (prefix + key_path(path)).rstrip(".")
        msg = _message(err, factor, unit)
        if err["type"] == "missing" and isinstance(err["loc"][-1], int):
            msg = f"item [{err['loc'][-1]}] is missing"
        elif err["type"] == "union_tag_not_found":
            tags = _tags(model, data, path) if model is not None else []
            msg = "give its type" + (f": one of {', '.join(tags)}" if tags else "")
        if msg.startswith(f"{file}:"):  # one of our own validators' complete messages
            if msg not in whole:
                whole.append(msg)
            continue
        loc = shown
        if err["type"] == "extra_forbidden":
            key = path[-1] if path else err["loc"][-1]
            msg = "unknown key"
            hint = _suggest(str(key), model, data, path[:-1], units)
            tail[loc] = "" if hint.startswith("; allowed") and hint in tail.values() else hint
        value = err.get("input")
        msgs = found.setdefault(loc, [])
        if msg not in msgs:
            msgs.append(msg)
        shows_value = err["type"] != "missing" or isinstance(err["loc"][-1], int)
        if shows_value and loc not in got and not isinstance(value, Mapping):
            if unit and isinstance(value, int | float) and not isinstance(value, bool):
                got[loc] = f" (got {value / factor:.6g} {unit})"
            else:
                got[loc] = f" (got {_short(value)})"
    lines = list(whole)
    for loc, msgs in found.items():
        text = msgs[0] + "".join(" or " + m.removeprefix("Input should be ") for m in msgs[1:])
        at = f"{loc}: " if loc else ""
        if not lines:  # the file once, first on the line
            at = f"{file}: {at}"
        lines.append(f"{at}{text}{got.get(loc, '')}{tail.get(loc, '')}")
    more = f"; and {len(lines) - 5} more" if len(lines) > 5 else ""
    return "; ".join(lines[:5]) + more


def validate_model(model: type[BaseModel], data: Any, *, file: str, prefix: str = "",
                   renamed: Mapping[str, tuple[str, float, str]] | None = None,
                   units: bool = False) -> Any:
    """Validate ``data`` as ``model``; any error becomes one ConfigError line.

    The validators see ``{"file": file, "prefix": prefix}`` as their context (for
    :func:`prs3opt.config.where`).

    Raises
    ------
    ConfigError
        :func:`format_validation_error`'s line.
    """
    field = model.model_fields.get("source")
    if field is not None and field.exclude and isinstance(data, Mapping) and "source" in data:
        # the loader records where a model came from; a file cannot say it came from elsewhere
        raise ConfigError(f"{file}: {prefix}source: unknown key (got {data['source']!r});"
                          " prs3opt records the file a model was read from itself")
    try:
        return model.model_validate(data, context={"file": file, "prefix": prefix})
    except ValidationError as exc:
        raise ConfigError(format_validation_error(
            exc, file, prefix, renamed, data=data, model=model, units=units)) from None


def validate_value(annotation: Any, value: Any, *, where: str) -> Any:
    """Validate one value (a command-line option, an API argument) as a file's field type.

    Parameters
    ----------
    annotation : type
        The field's type, e.g. :data:`prs3opt.exercise.Intervals`.
    value : object
        The value.
    where : str
        What gave the value (``--intervals``), first on the error line.

    Raises
    ------
    ConfigError
        ``--intervals: Input should be greater than or equal to 10 (got 3)``.
    """
    from pydantic import TypeAdapter

    try:
        return TypeAdapter(annotation).validate_python(value)
    except ValidationError as exc:
        raise ConfigError(format_validation_error(exc, where)) from None
