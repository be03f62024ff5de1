"""Options declared once: a stage's frozen dataclass is its config, its ``--help`` and its checks.

A field's docstring (the string literal right after it) becomes its help text, its default is
shown beside it, and ``field(metadata=...)`` adds what argparse and validation need:

- ``flag``: the option's name when it differs from ``--field-name``;
- ``choices``: allowed values (checked in :func:`validate`, listed in ``--help``);
- ``min`` / ``max`` (inclusive) and ``gt`` (exclusive lower bound) for numbers;
- ``parse``: a function that reads the option's text (e.g. ``640x480`` into a pair);
- ``pattern`` (a regular expression a string must match) and ``min_items`` for lists;
- ``cli=False`` to keep a field out of the command line (set by code only).

:func:`config_properties` turns the same declarations into the workflow config's JSON schema
(``subscene config-schema``), so an option is settable from ``config.yaml`` without being
declared again.

A stage that nests another stage's options (reconstruct's CPU stereo settings) adds them with
``prefix="dense_"``: ``--dense-<flag>`` on the command line, ``dense_<field>`` in the namespace,
read back with ``from_args(Cls, args, prefix="dense_")``.

Types understood: ``bool`` (``--x/--no-x``), ``int``, ``float``, ``str``, ``Path``, their
``| None`` forms, and ``tuple[int, ...]`` / ``tuple[float, ...]`` / ``tuple[str, ...]`` given
comma-separated (``--gaps 0,1,2``; values may hold spaces, e.g. ``--classes "cell phone,cup"``).
"""

from __future__ import annotations

import argparse
import ast
import dataclasses
import inspect
import math
import re
import textwrap
import types
import typing
from functools import cache
from pathlib import Path
from typing import Any, TypeVar

from subscene.core.errors import ConfigError

T = TypeVar("T")


@cache
def field_docs(cls: type) -> dict[str, str]:
    """Attribute docstrings of a dataclass and its bases, by field name."""
    docs: dict[str, str] = {}
    for klass in reversed(cls.__mro__):
        if not dataclasses.is_dataclass(klass):
            continue
        try:
            source = textwrap.dedent(inspect.getsource(klass))
        except (OSError, TypeError):
            continue
        body = ast.parse(source).body[0].body  # type: ignore[attr-defined]
        for node, nxt in zip(body, body[1:], strict=False):
            if (isinstance(node, ast.AnnAssign) and isinstance(node.target, ast.Name)
                    and isinstance(nxt, ast.Expr) and isinstance(nxt.value, ast.Constant)
                    and isinstance(nxt.value.value, str)):
                docs[node.target.id] = " ".join(nxt.value.value.split())
    return docs


def _resolved_types(cls: type) -> dict[str, Any]:
    return typing.get_type_hints(cls)


def _unwrap_optional(tp: Any) -> tuple[Any, bool]:
    if typing.get_origin(tp) in (typing.Union, types.UnionType):
        args = [a for a in typing.get_args(tp) if a is not type(None)]
        if len(args) == 1:
            return args[0], True
    return tp, False


def _element_type(tp: Any) -> Any | None:
    """int for ``tuple[int, ...]`` (and list[int]); None for scalars."""
    if typing.get_origin(tp) in (tuple, list):
        args = [a for a in typing.get_args(tp) if a is not Ellipsis]
        return args[0] if args else str
    return None


def _scalar(tp: Any, text: str, what: str) -> Any:
    if tp is bool:
        low = text.strip().lower()
        if low in ("1", "true", "yes", "on"):
            return True
        if low in ("0", "false", "no", "off"):
            return False
        raise ConfigError(f"{what}: {text!r} is not a boolean (true/false)")
    try:
        value = tp(text.strip()) if tp in (int, float) else tp(text)
    except ValueError as exc:
        raise ConfigError(f"{what}: {text!r} is not a valid {tp.__name__}") from exc
    return value


def parse_list(text: str, element: type, what: str) -> tuple[Any, ...]:
    """``"0,1,2"`` -> ``(0, 1, 2)``; an empty string is an empty tuple."""
    if str(text).strip() == "":
        return ()
    parts = [p.strip() for p in str(text).split(",")]
    if any(p == "" for p in parts):
        raise ConfigError(f"{what}: {text!r} has an empty item; give comma-separated values")
    return tuple(_scalar(element, p, what) for p in parts)


def flag_of(f: dataclasses.Field, prefix: str = "") -> str:
    flag = f.metadata.get("flag", "--" + f.name.replace("_", "-"))
    return "--" + prefix.replace("_", "-") + flag[2:] if prefix else flag


def _default_text(value: Any) -> str:
    if isinstance(value, tuple | list):
        return ",".join(map(str, value)) or '""'
    if value is None:
        return "none"
    if isinstance(value, str) and value == "":
        return '""'
    return str(value)


def field_default(f: dataclasses.Field) -> Any:
    """A field's declared default (calling its factory), or ``dataclasses.MISSING``."""
    if f.default is not dataclasses.MISSING:
        return f.default
    if f.default_factory is not dataclasses.MISSING:  # type: ignore[misc]
        return f.default_factory()  # type: ignore[misc]
    return dataclasses.MISSING


def add_options(parser: argparse.ArgumentParser, cls: type, skip: tuple[str, ...] = (),
                group: str | None = None, prefix: str = "") -> None:
    """One command-line option per field of ``cls``; help shows the meaning and the default.

    Values stay unparsed (argparse ``type`` is not used for lists) so :func:`from_args` can
    name the option in its error instead of argparse's generic message.
    """
    target = parser.add_argument_group(group) if group else parser
    docs = field_docs(cls)
    hints = _resolved_types(cls)
    for f in dataclasses.fields(cls):
        if f.name in skip or not f.metadata.get("cli", True) or not f.init:
            continue
        tp, optional = _unwrap_optional(hints[f.name])
        default = field_default(f)
        help_text = docs.get(f.name, "")
        choices = f.metadata.get("choices")
        if choices:
            help_text += f" [{'|'.join(map(str, choices))}]"
        if default is not dataclasses.MISSING:
            help_text += f" (default: {_default_text(default)})"
        flag = flag_of(f, prefix)
        if flag != "--" + (prefix + f.name).replace("_", "-"):
            help_text += f" [config key: {prefix + f.name}]"
        help_text = help_text.replace("%", "%%")
        kwargs: dict[str, Any] = {"dest": prefix + f.name, "help": help_text.strip()}
        if default is dataclasses.MISSING:
            kwargs["required"] = True
        else:
            kwargs["default"] = argparse.SUPPRESS
        if tp is bool and not optional:
            target.add_argument(flag, action=argparse.BooleanOptionalAction, **kwargs)
            continue
        element = _element_type(tp)
        metavar = f.metadata.get("metavar")
        if metavar is None:
            if element is not None:
                metavar = f"{getattr(element, '__name__', 'X').upper()},..."
            else:
                metavar = "PATH" if tp is Path else getattr(tp, "__name__", "X").upper()
        target.add_argument(flag, metavar=metavar, **kwargs)


def from_args(cls: type[T], args: argparse.Namespace, prefix: str = "", **overrides: Any) -> T:
    """Build ``cls`` from parsed arguments: fields not given keep the dataclass default."""
    hints = _resolved_types(cls)
    values: dict[str, Any] = {}
    for f in dataclasses.fields(cls):
        if f.name in overrides or not hasattr(args, prefix + f.name):
            continue
        raw = getattr(args, prefix + f.name)
        parse = f.metadata.get("parse")
        if parse is not None and isinstance(raw, str):
            values[f.name] = parse(raw)
        else:
            values[f.name] = coerce(hints[f.name], raw, flag_of(f, prefix))
    values.update(overrides)
    return cls(**values)


def coerce(tp: Any, raw: Any, what: str) -> Any:
    """Turn a command-line string (or a config value) into the field's type."""
    inner, optional = _unwrap_optional(tp)
    if raw is None:
        return None
    if optional and isinstance(raw, str) and raw.strip().lower() in ("", "none", "null"):
        return None
    element = _element_type(inner)
    if element is not None:
        if isinstance(raw, str):
            return parse_list(raw, element, what)
        return tuple(_scalar(element, str(v), what) if not isinstance(v, element) else v
                     for v in raw)
    if isinstance(raw, str) and inner in (int, float, bool):
        return _scalar(inner, raw, what)
    if inner is Path and not isinstance(raw, Path):
        return Path(raw)
    return raw


def validate(options: Any, stage: str) -> None:
    """Check ``choices``/``min``/``max``/``gt`` metadata and finite numbers of every field.

    Call it from ``__post_init__``; the message names the stage, the field and its flag.
    """
    for f in dataclasses.fields(options):
        value = getattr(options, f.name)
        meta = f.metadata
        name = f"{stage} {f.name} ({flag_of(f)})"
        items = value if isinstance(value, tuple | list) else (value,)
        if isinstance(value, tuple | list) and len(value) < meta.get("min_items", 0):
            raise ConfigError(f"{name}: give at least {meta['min_items']} value(s)")
        for v in items:
            if isinstance(v, str) and "pattern" in meta and not re.fullmatch(meta["pattern"], v):
                raise ConfigError(f"{name}: {v!r} does not match {meta['pattern']}")
            if v is None:
                continue
            if "choices" in meta and v not in meta["choices"]:
                raise ConfigError(f"{name}: {v!r} is not one of {', '.join(map(str, meta['choices']))}")
            if isinstance(v, bool) or not isinstance(v, int | float):
                continue
            if isinstance(v, float) and not math.isfinite(v):
                raise ConfigError(f"{name}: {v!r} is not a finite number")
            if "min" in meta and v < meta["min"]:
                raise ConfigError(f"{name}: {v!r} is below the minimum {meta['min']}")
            if "max" in meta and v > meta["max"]:
                raise ConfigError(f"{name}: {v!r} is above the maximum {meta['max']}")
            if "gt" in meta and not v > meta["gt"]:
                raise ConfigError(f"{name}: {v!r} must be greater than {meta['gt']}")


def opt(default: Any = dataclasses.MISSING, *, factory: Any = dataclasses.MISSING,
        **metadata: Any) -> Any:
    """``dataclasses.field`` with option metadata, e.g. ``opt(0.5, min=0, max=1)``."""
    if factory is not dataclasses.MISSING:
        return dataclasses.field(default_factory=factory, metadata=metadata)
    return dataclasses.field(default=default, metadata=metadata)


def _json_type(tp: Any) -> dict[str, Any]:
    """JSON-schema type of a field type (what a config file may hold for it)."""
    inner, optional = _unwrap_optional(tp)
    element = _element_type(inner)
    if element is not None:
        # a class name given in YAML as a bare number (a numeric id) is a string on the command line
        items = {"type": ["string", "integer"]} if element is str else _json_type(element)
        # a string is the command line's comma-separated form ("" for none)
        spec: dict[str, Any] = {"type": ["array", "string"], "items": items}
        fixed = [a for a in typing.get_args(inner) if a is not Ellipsis]
        if typing.get_origin(inner) is tuple and Ellipsis not in typing.get_args(inner):
            spec["minItems"] = spec["maxItems"] = len(fixed)
    elif inner is bool:
        spec = {"type": "boolean"}
    elif inner is int:
        spec = {"type": "integer"}
    elif inner is float:
        spec = {"type": "number"}
    else:  # str and Path
        spec = {"type": "string"}
    if optional:
        kinds = spec["type"] if isinstance(spec["type"], list) else [spec["type"]]
        spec["type"] = [*kinds, "null"]
    return spec


def _json_bounds(f: dataclasses.Field, spec: dict[str, Any]) -> dict[str, Any]:
    """Choices and bounds of a field, on its items where it is a list."""
    is_list = "items" in spec
    target = spec["items"] if is_list else spec
    meta = f.metadata
    if "choices" in meta:
        nullable = not is_list and isinstance(target.get("type"), list)
        target.pop("type", None)
        target["enum"] = list(meta["choices"]) + ([None] if nullable else [])
    for key, word in (("min", "minimum"), ("max", "maximum"), ("gt", "exclusiveMinimum"),
                      ("pattern", "pattern")):
        if key in meta:
            target[word] = meta[key]
    if "min_items" in meta:
        spec["minItems"] = meta["min_items"]
    return spec


def config_properties(cls: type, prefix: str = "", skip: tuple[str, ...] = ()
                      ) -> dict[str, dict[str, Any]]:
    """JSON-schema properties of the command-line fields of ``cls``, keyed by config key
    (``prefix`` + field name, the argparse destination).

    Each property carries ``x-flag``, the option that the workflow's ``stage_args`` (in
    workflow/rules/common.smk) writes for the key, so the rule files need not know the flags,
    and no ``default``: a key left out of the config takes the stage's own default, the one
    ``--help`` shows.
    """
    docs = field_docs(cls)
    hints = _resolved_types(cls)
    props: dict[str, dict[str, Any]] = {}
    for f in dataclasses.fields(cls):
        if f.name in skip or not f.metadata.get("cli", True) or not f.init:
            continue
        spec = _json_bounds(f, _json_type(hints[f.name]))
        doc = docs.get(f.name, "")
        default = field_default(f)
        if default is not dataclasses.MISSING:
            doc += f" (stage default: {_default_text(default)})"
        props[prefix + f.name] = {**spec, "description": doc.strip(), "x-flag": flag_of(f, prefix)}
    return props
