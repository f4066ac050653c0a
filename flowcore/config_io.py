"""Strict YAML <-> frozen dataclass loading: unknown keys are errors, nested dataclasses recurse."""

from __future__ import annotations

import dataclasses
import math
import re
import types
import typing
from pathlib import Path
from typing import Any, TypeVar

import yaml

from flowcore.errors import DataFormatError

T = TypeVar("T")


def from_dict(cls: type[T], data: dict[str, Any] | None, *, where: str = "") -> T:
    """Build dataclass ``cls`` from ``data``; unknown keys and wrong types raise ValueError.

    Every value is checked against its field's type hint before the dataclass is built
    (:func:`check_type`: an ``int`` field takes an int and not 1.5, "4" or true; a
    ``float`` field takes a finite number; a tuple field a list), so a bad value is
    refused with its key (``schedule.batch_size: must be an int, got 1.5``) instead of
    failing later inside the work. Nested dataclass fields are built recursively; lists
    become tuples where the field is a tuple. Range checks are the dataclasses' own
    ``__post_init__``.
    """
    if data is None:
        data = {}
    if not isinstance(data, dict):
        raise ValueError(
            f"{where or cls.__name__}: must be a mapping of keys to values, got {_short(data)}"
        )
    data = dict(data)
    hints = typing.get_type_hints(cls)
    names = {f.name for f in dataclasses.fields(cls)}
    unknown = sorted(set(data) - names, key=str)
    if unknown:
        raise ValueError(
            f"unknown key(s) {unknown} in {where or cls.__name__}; allowed: {sorted(names)}"
        )
    kwargs = {}
    for f in dataclasses.fields(cls):
        if f.name not in data:
            continue
        key = f"{where}.{f.name}" if where else f.name
        kwargs[f.name] = check_type(data[f.name], hints[f.name], key)
    try:
        return cls(**kwargs)
    except (TypeError, ValueError) as exc:
        msg = str(exc)
        if where and not msg.startswith(where):
            msg = f"{where}: {msg}"  # the section, when the class's own message lacks it
        elif not where and isinstance(exc, TypeError):
            msg = f"{cls.__name__}: {msg}"
        raise ValueError(msg) from None


def _short(value: Any, limit: int = 60) -> str:
    text = repr(value)
    return text if len(text) <= limit else text[: limit - 3] + "..."


_KIND = {bool: "a bool (true or false)", int: "an int", float: "a number", str: "a string"}


def check_type(value: Any, hint: Any, key: str) -> Any:
    """``value`` checked against the type hint ``hint`` (ValueError naming ``key``).

    Returns the value, with lists turned into tuples for tuple hints and nested mappings
    built into their dataclasses. Floats must be finite; bools are not numbers.
    """
    origin = typing.get_origin(hint)
    args = typing.get_args(hint)
    if dataclasses.is_dataclass(hint):
        if not isinstance(value, dict):
            raise ValueError(f"{key}: must be a mapping of keys to values, got {_short(value)}")
        return from_dict(hint, value, where=key)
    if origin in (typing.Union, types.UnionType):
        if value is None and type(None) in args:
            return None
        options = [a for a in args if a is not type(None)]
        errors = []
        for option in options:
            try:
                return check_type(value, option, key)
            except ValueError as exc:
                errors.append(str(exc).removeprefix(f"{key}: "))
        allowed = " or ".join(errors) if len(options) > 1 else errors[0]
        if type(None) in args:
            allowed += " (or null)"
        raise ValueError(f"{key}: {allowed}")
    if origin is typing.Literal:
        if value not in args or isinstance(value, bool) != any(isinstance(a, bool) for a in args):
            raise ValueError(f"{key}: must be one of {list(args)}, got {_short(value)}")
        return value
    if origin is tuple:
        if isinstance(value, str) or not isinstance(value, (list, tuple)):
            raise ValueError(
                f"{key}: must be a list, got {_short(value)}"
                + (f" (write [{value!r}] for a list of one)" if isinstance(value, str) else "")
            )
        if len(args) == 2 and args[1] is Ellipsis:
            return tuple(check_type(v, args[0], f"{key}[{i}]") for i, v in enumerate(value))
        if len(value) != len(args):
            raise ValueError(f"{key}: must be a list of {len(args)} values, got {_short(value)}")
        return tuple(
            check_type(v, a, f"{key}[{i}]")
            for i, (v, a) in enumerate(zip(value, args, strict=True))
        )
    if hint is bool:
        if not isinstance(value, bool):
            raise ValueError(f"{key}: must be {_KIND[bool]}, got {_short(value)}")
        return value
    if hint is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise ValueError(f"{key}: must be {_KIND[int]}, got {_short(value)}")
        return value
    if hint is float:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ValueError(f"{key}: must be {_KIND[float]}, got {_short(value)}")
        if not math.isfinite(value):
            raise ValueError(f"{key}: must be a finite number, got {value!r}")
        return value
    if hint is str:
        if not isinstance(value, str):
            raise ValueError(f"{key}: must be {_KIND[str]}, got {_short(value)}")
        return value
    return value  # Any and other hints: the dataclass checks them


def to_dict(obj: Any) -> dict[str, Any]:
    """Dataclass -> plain dict of builtins (tuples become lists), for YAML and JSON."""

    def plain(v: Any) -> Any:
        if dataclasses.is_dataclass(v):
            return {f.name: plain(getattr(v, f.name)) for f in dataclasses.fields(v)}
        if isinstance(v, (tuple, list)):
            return [plain(x) for x in v]
        return v

    return plain(obj)


class _StrictLoader(yaml.SafeLoader):
    """``yaml.SafeLoader`` that refuses duplicate keys and reads YAML 1.2 floats.

    PyYAML follows YAML 1.1, where ``1e-5`` (no dot) and ``1e30`` are strings; a config
    then fails deep inside the work. Here they are floats, as in YAML 1.2 and JSON.
    """


def _mapping_without_duplicates(loader: yaml.SafeLoader, node: yaml.MappingNode, deep=False):
    seen: dict[Any, int] = {}
    for key_node, _ in node.value:
        key = loader.construct_object(key_node, deep=deep)
        try:
            first = seen.get(key)
        except TypeError:
            continue  # an unhashable key: construct_mapping names it
        if first is not None:
            raise yaml.constructor.ConstructorError(
                None,
                None,
                f"key {key!r} given twice (first on line {first + 1})",
                key_node.start_mark,
            )
        seen[key] = key_node.start_mark.line
    return loader.construct_mapping(node, deep=deep)


_StrictLoader.add_constructor(
    yaml.resolver.BaseResolver.DEFAULT_MAPPING_TAG, _mapping_without_duplicates
)
_StrictLoader.add_implicit_resolver(
    "tag:yaml.org,2002:float",
    re.compile(r"^[-+]?(?:[0-9][0-9_]*(?:\.[0-9_]*)?|\.[0-9_]+)[eE][-+]?[0-9]+$"),
    list("-+0123456789."),
)


def load_yaml(path: str | Path) -> dict[str, Any]:
    """Read a YAML mapping strictly: duplicate keys, bad UTF-8, unreadable files are
    :class:`DataFormatError` naming the file (and the line where YAML gives one)."""
    from flowcore.errors import UnreadableFileError

    path = Path(path)
    try:
        if path.is_dir():
            raise DataFormatError(path, "config file is a folder, expected a YAML file")
        if not path.is_file():
            raise DataFormatError(path, "config file does not exist")
        raw = path.read_bytes()
    except OSError as exc:
        raise UnreadableFileError(path, exc.strerror or type(exc).__name__) from None
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError as exc:
        line = raw[: exc.start].count(b"\n") + 1
        raise DataFormatError(
            path, f"not UTF-8 text (byte 0x{raw[exc.start]:02x} at offset {exc.start})", line=line
        ) from None
    try:
        data = yaml.load(text, Loader=_StrictLoader)  # noqa: S506 (a SafeLoader subclass)
    except yaml.MarkedYAMLError as exc:
        mark = exc.problem_mark or exc.context_mark
        problem = exc.problem or str(exc)
        if mark is not None:
            raise DataFormatError(path, f"not valid YAML: {problem}", line=mark.line + 1) from None
        raise DataFormatError(path, f"not valid YAML: {problem}") from None
    except yaml.YAMLError as exc:
        raise DataFormatError(path, f"not valid YAML: {' '.join(str(exc).split())}") from None
    if not isinstance(data, dict):
        raise DataFormatError(path, "a config file must hold a mapping at the top level")
    return data


def dump_yaml(data: dict[str, Any], path: str | Path) -> None:
    """Write YAML atomically (temp file + rename)."""
    from flowcore.fileio import atomic_write_text

    atomic_write_text(path, yaml.safe_dump(data, sort_keys=False))


def check_int(key: str, value: Any, *, lo: int | None = None, hi: int | None = None) -> None:
    """ValueError naming ``key`` unless ``value`` is an int (not a bool) in [lo, hi]."""
    if isinstance(value, bool) or not isinstance(value, int):
        raise ValueError(f"{key}: must be an int, got {_short(value)}")
    if lo is not None and value < lo:
        raise ValueError(f"{key}: must be >= {lo}, got {value}")
    if hi is not None and value > hi:
        raise ValueError(f"{key}: must be <= {hi}, got {value}")


def check_number(
    key: str,
    value: Any,
    *,
    lo: float | None = None,
    hi: float | None = None,
    lo_open: bool = False,
    hi_open: bool = False,
) -> None:
    """ValueError naming ``key`` unless ``value`` is a finite number in the range
    (``lo_open``/``hi_open``: the bound itself is excluded)."""
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise ValueError(f"{key}: must be a number, got {_short(value)}")
    if not math.isfinite(value):
        raise ValueError(f"{key}: must be a finite number, got {value!r}")
    if lo is not None and (value <= lo if lo_open else value < lo):
        raise ValueError(f"{key}: must be {'>' if lo_open else '>='} {lo:g}, got {value!r}")
    if hi is not None and (value >= hi if hi_open else value > hi):
        raise ValueError(f"{key}: must be {'<' if hi_open else '<='} {hi:g}, got {value!r}")
