"""Settings loading: one frozen dataclass per component, resolved once as CLI > env > file > default.

A TOML file holds one table per component (``[estimator]``, ``[alerts]``, ``[ingest]``, ``[zenoh]``,
``[mcap]`` …). Environment variables are ``UAVFDD_<SECTION>_<FIELD>`` (upper case). Nothing is read
at import time: callers build their settings explicitly with :func:`load`.
"""

from __future__ import annotations

import dataclasses
import os
import sys
import types
import typing
from collections.abc import Mapping
from pathlib import Path
from typing import Any, TypeVar

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover
    import tomli as tomllib

T = TypeVar("T")


class ConfigError(ValueError):
    """A setting could not be parsed; the message names the section, field and value."""


def read_file(path: str | os.PathLike[str] | None) -> dict[str, Any]:
    """Parse a TOML settings file (``{}`` for ``None``)."""
    if path is None:
        return {}
    p = Path(path)
    try:
        with p.open("rb") as fh:
            return tomllib.load(fh)
    except FileNotFoundError as exc:
        raise ConfigError(f"config file not found: {p}") from exc
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"config file {p} is not valid TOML: {exc}") from exc


def _coerce(tp: Any, value: Any, where: str) -> Any:
    origin = typing.get_origin(tp)
    args = typing.get_args(tp)
    if origin is typing.Union or origin is types.UnionType:
        if value is None or (isinstance(value, str) and value.lower() in ("none", "")):
            if type(None) in args:
                return None
        non_none = [a for a in args if a is not type(None)]
        last: Exception | None = None
        for a in non_none:
            try:
                return _coerce(a, value, where)
            except ConfigError as exc:
                last = exc
        raise last or ConfigError(f"{where}: cannot parse {value!r}")
    if origin in (tuple, list):
        if isinstance(value, str):
            value = [v.strip() for v in value.split(",") if v.strip()]
        if not isinstance(value, (list, tuple)):
            raise ConfigError(f"{where}: expected a list, got {value!r}")
        inner = args[0] if args else Any
        items = [_coerce(inner, v, where) for v in value] if inner is not Any and inner is not Ellipsis else list(value)
        return tuple(items) if origin is tuple else items
    if tp is bool:
        if isinstance(value, bool):
            return value
        if isinstance(value, str) and value.lower() in ("1", "true", "yes", "on"):
            return True
        if isinstance(value, str) and value.lower() in ("0", "false", "no", "off"):
            return False
        raise ConfigError(f"{where}: expected true/false, got {value!r}")
    if tp in (int, float):
        if isinstance(value, bool):
            raise ConfigError(f"{where}: expected {tp.__name__}, got {value!r}")
        try:
            number = float(value) if tp is float else _integer(value)
        except (TypeError, ValueError, OverflowError) as exc:
            raise ConfigError(f"{where}: expected {tp.__name__}, got {value!r}") from exc
        return number
    if tp is str:
        return str(value)
    return value


def _integer(value: Any) -> int:
    """An int from an int, a whole float or a string of either (``"8"``, ``8.0``); else ValueError."""
    if isinstance(value, str):
        value = value.strip()
        try:
            return int(value)
        except ValueError:
            value = float(value)
    if isinstance(value, float) and not value.is_integer():
        raise ValueError(f"not a whole number: {value!r}")
    return int(value)


def unknown_sections(environ: Mapping[str, str], sections: Any) -> list[str]:
    """``UAVFDD_<SECTION>_…`` variables whose section is none of ``sections`` (a typo in the section)."""
    prefixes = tuple(f"UAVFDD_{name.upper()}_" for name in sections)
    return sorted(k for k in environ if k.startswith("UAVFDD_") and not k.startswith(prefixes))


def _is_settings(tp: Any) -> bool:
    return isinstance(tp, type) and dataclasses.is_dataclass(tp)


def load(
    cls: type[T],
    section: str,
    file_data: Mapping[str, Any] | None = None,
    overrides: Mapping[str, Any] | None = None,
    environ: Mapping[str, str] | None = None,
) -> T:
    """Build the frozen dataclass ``cls`` from defaults < file ``[section]`` < env < ``overrides``.

    ``overrides`` are the CLI values; entries that are ``None`` mean "not given" and are skipped.
    A field whose type is itself a settings dataclass is a nested table: ``[estimator.stuck]`` in
    the file, ``UAVFDD_ESTIMATOR_STUCK_<FIELD>`` in the environment, a mapping (or an instance) in
    ``overrides``. Unknown keys in the file section, and environment variables under the section's
    prefix that name no setting, raise :class:`ConfigError` so typos do not pass silently; so does
    a value the dataclass rejects, with the field named.
    """
    environ = os.environ if environ is None else environ
    hints = typing.get_type_hints(cls)
    fields = {f.name: f for f in dataclasses.fields(cls)}  # type: ignore[arg-type]
    nested = {n for n in fields if _is_settings(hints[n])}
    table = _table(file_data, section)
    unknown = set(table) - set(fields)
    if unknown:
        raise ConfigError(f"[{section}]: unknown setting(s) {sorted(unknown)}; known: {sorted(fields)}")
    prefix = "UAVFDD_" + section.upper().replace(".", "_") + "_"
    known_env = {prefix + n.upper() for n in fields if n not in nested}
    nested_env = tuple(prefix + n.upper() + "_" for n in nested)
    stray = [k for k in environ if k.startswith(prefix) and k not in known_env and not k.startswith(nested_env)]
    if stray:
        raise ConfigError(f"environment: unknown setting(s) {sorted(stray)}; known under {prefix}*: "
                          f"{sorted(n.upper() for n in fields)}")
    values: dict[str, Any] = {}
    for name, v in table.items():
        if name not in nested:
            values[name] = _coerce(hints[name], v, f"[{section}].{name}")
    for name in fields:
        if name not in nested and prefix + name.upper() in environ:
            values[name] = _coerce(hints[name], environ[prefix + name.upper()], prefix + name.upper())
    overrides = dict(overrides or {})
    for name, v in overrides.items():
        if v is None:
            continue
        if name not in fields:
            raise ConfigError(f"{section}: unknown setting {name!r}")
        if name not in nested:
            values[name] = _coerce(hints[name], v, f"--{name.replace('_', '-')}")
    for name in nested:
        sub = overrides.get(name)
        if _is_settings(type(sub)):
            values[name] = sub
        else:
            values[name] = load(hints[name], f"{section}.{name}", file_data, sub, environ)
    try:
        return cls(**values)
    except (TypeError, ValueError) as exc:
        msg = str(exc)
        raise ConfigError(msg if msg.startswith("[") else f"[{section}]: {msg}") from exc


def _table(file_data: Mapping[str, Any] | None, section: str) -> dict[str, Any]:
    """The file's table for a dotted section name (``{}`` if absent)."""
    table: Any = file_data or {}
    for part in section.split("."):
        table = table.get(part, {}) if isinstance(table, Mapping) else {}
    if not isinstance(table, Mapping):
        raise ConfigError(f"[{section}] must be a table")
    return dict(table)
