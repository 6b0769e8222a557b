"""A command's settings, resolved once: the components' frozen dataclasses gathered in one aggregate.

An aggregate is a frozen dataclass whose fields hold the components' settings; each is read from
the TOML table of the field's name (README, "Settings"): command line > environment
``UAVFDD_<SECTION>_<FIELD>`` > file > defaults, by :func:`uavfdd.config.load`.
:class:`MonitorSettings` is the aggregate of ``uavfdd monitor``, ``replay`` and ``demo``;
:class:`~uavfdd.review.run.ReviewSettings` that of ``uavfdd review``, whose own fields come from its
``[review]`` table. :func:`load_aggregate` builds either; :func:`load_settings` the monitor's.
"""

from __future__ import annotations

import dataclasses
import os
import typing
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any, TypeVar

from .config import ConfigError, load, read_file, unknown_sections
from .estimator.alerts import AlertSettings
from .estimator.settings import EstimatorSettings
from .estimator.vehicle_file import VehicleSettings
from .ingest import IngestSettings
from .monitor.options import MonitorOptions

# ZenohSettings / McapSettings are plain dataclasses; their sinks are imported only when built.
from .sinks.foxglove_live import FoxgloveSettings
from .sinks.mcap_sink import McapSettings
from .sinks.zenoh_sink import ZenohSettings

if TYPE_CHECKING:
    from _typeshed import DataclassInstance

A = TypeVar("A", bound="DataclassInstance")


@dataclass(frozen=True)
class MonitorSettings:
    """Everything the pipeline needs, one frozen dataclass per component."""

    ingest: IngestSettings = field(default_factory=IngestSettings)
    estimator: EstimatorSettings = field(default_factory=EstimatorSettings)
    alerts: AlertSettings = field(default_factory=AlertSettings)
    zenoh: ZenohSettings = field(default_factory=ZenohSettings)
    mcap: McapSettings = field(default_factory=McapSettings)
    foxglove: FoxgloveSettings = field(default_factory=FoxgloveSettings)
    monitor: MonitorOptions = field(default_factory=MonitorOptions)
    vehicle: VehicleSettings = field(default_factory=VehicleSettings)


SECTIONS = tuple(f.name for f in dataclasses.fields(MonitorSettings))
"""The tables a monitor settings file may hold."""
OTHER_TABLES = ("review",)
"""Tables of other commands: their ``UAVFDD_<TABLE>_*`` variables may be set while a monitor runs."""


def load_aggregate(
    cls: type[A],
    config_file: str | os.PathLike[str] | None = None,
    overrides: Mapping[str, Mapping[str, Any]] | None = None,
    environ: Mapping[str, str] | None = None,
    *,
    table: str | None = None,
    strict: bool = True,
) -> A:
    """Build the aggregate ``cls``: each field that is a settings dataclass from the table of its name,
    the other fields (if any) from ``[table]``.

    ``overrides[section]`` are the command line's values (``None``: not given). With ``strict``, a
    top-level table that ``cls`` does not read is an error (typos must not pass silently); ``uavfdd
    review`` reads its tables only, so one file may also hold the monitor's.
    Raises :class:`~uavfdd.config.ConfigError` (a ``ValueError``) naming the bad setting.
    """
    data = read_file(config_file)
    components = _components(cls)
    if strict:
        known = [*([table] if table is not None else []), *components]
        unknown = [k for k, v in data.items() if isinstance(v, dict) and k not in known]
        if unknown:
            raise ConfigError(f"{config_file}: unknown table(s) {sorted(unknown)}; known: {known}")
        stray = unknown_sections(os.environ if environ is None else environ, [*known, *OTHER_TABLES])
        if stray:
            raise ConfigError(f"environment: unknown setting(s) {stray}; the sections are "
                              f"{', '.join('UAVFDD_' + k.upper() + '_*' for k in known)}")
    overrides = overrides or {}
    try:
        own = load(cls, table, data, overrides.get(table), environ) if table is not None else None
        parts: dict[str, Any] = {
            name: load(tp, name, data, overrides.get(name), environ) for name, tp in components.items()
        }
        return cls(**parts) if own is None else dataclasses.replace(own, **parts)
    except ConfigError:
        raise
    except (ValueError, TypeError) as exc:
        raise ConfigError(str(exc)) from exc


def _components(cls: type) -> dict[str, type]:
    """The fields of ``cls`` that hold a component's settings dataclass, by name, in field order."""
    hints = typing.get_type_hints(cls)
    return {f.name: hints[f.name] for f in dataclasses.fields(cls) if dataclasses.is_dataclass(hints[f.name])}


def load_settings(
    config_file: str | os.PathLike[str] | None = None,
    overrides: Mapping[str, Mapping[str, Any]] | None = None,
    environ: Mapping[str, str] | None = None,
) -> MonitorSettings:
    """Resolve the monitor's settings once: CLI ``overrides[section]`` > env > file > defaults.

    The TOML file may hold the :data:`SECTIONS` tables (``[ingest]``, ``[estimator]``, ``[alerts]``,
    ``[zenoh]``, ``[mcap]``, ``[foxglove]``, ``[monitor]``); other top-level tables are an error.
    Raises :class:`~uavfdd.config.ConfigError` (a ``ValueError``) naming the bad setting.
    """
    settings = load_aggregate(MonitorSettings, config_file, overrides, environ)
    validate(settings)
    return settings


def read_vehicle(path: str | os.PathLike[str]) -> VehicleSettings:
    """The ``[vehicle]`` table of a ``VEHICLE.toml`` (``uavfdd calibrate``); :class:`ConfigError`
    naming the field if it is malformed or missing."""
    data = read_file(path)
    if "vehicle" not in data:
        raise ConfigError(f"{path}: no [vehicle] table (uavfdd calibrate writes one)")
    try:
        return load(VehicleSettings, "vehicle", data, None, {})
    except ConfigError as exc:
        raise ConfigError(f"{path}: {exc}") from exc


def validate(settings: MonitorSettings) -> None:
    """Check what the dataclasses cannot check alone (estimator method / profile), before anything opens."""
    try:
        settings.estimator.noise()
        settings.estimator.dmae_params((0, 1, 2))
    except ValueError as exc:
        raise ConfigError(f"[estimator]: {exc}") from exc
