"""Typed companion configuration: companion/defaults.toml overlaid by the user's TOML.

Every number the companion uses has a documented default in defaults.toml; this module only
checks and types them. Errors name the file, the field, what was expected and what was seen.
The [humaq] table is handed unchanged to the learning core's own loader.
"""

from __future__ import annotations

import copy
import math
import tomllib
import types
import typing
from collections.abc import Set as AbstractSet
from dataclasses import dataclass, fields, is_dataclass
from importlib import resources
from pathlib import Path
from typing import Any

DEFAULTS_NAME = "defaults.toml"


class ConfigError(ValueError):
    """A configuration file or value is wrong; the message says where and how."""


@dataclass(frozen=True)
class SigningConfig:
    key_file: str
    key_env: str
    reject_unsigned: bool
    link_id: int


@dataclass(frozen=True)
class ReconnectConfig:
    enabled: bool
    attempts: int
    backoff_initial_s: float
    backoff_max_s: float
    resume: bool


@dataclass(frozen=True)
class LinkConfig:
    url: str
    connect_timeout_s: float
    link_loss_timeout_s: float
    poll_s: float
    clock_leap_s: float
    clock_leap_confirm: int
    signing: SigningConfig
    reconnect: ReconnectConfig


@dataclass(frozen=True)
class IdentityConfig:
    sysid: int
    compid: int
    autopilot_sysid: int
    autopilot_compid: int
    vehicle_type: int
    autopilot_type: int


@dataclass(frozen=True)
class HeartbeatConfig:
    rate_hz: float


@dataclass(frozen=True)
class CommandConfig:
    ack_timeout_s: float
    retries: int
    confirm_timeout_s: float
    failure_text_s: float
    param_timeout_s: float
    param_retries: int


@dataclass(frozen=True)
class ReadyConfig:
    timeout_s: float
    require_ekf: bool
    require_position: bool


@dataclass(frozen=True)
class SteeringConfig:
    method: str
    keepalive_hz: float
    wp_speed_default_m_s: float
    turn_in_place: bool
    turn_tolerance_deg: float
    turn_timeout_s: float


@dataclass(frozen=True)
class HeadConfig:
    servo: int
    pwm_us: tuple[int, ...]
    slew_deg_s: float
    settle_s: float
    sample_timeout_s: float
    alternate: bool


@dataclass(frozen=True)
class BatteryConfig:
    source: str
    battery_id: int
    process_noise_v2: float
    measurement_noise_v2: float
    low_v: float
    hysteresis_v: float
    critical_v: float
    min_valid_v: float
    max_valid_v: float


@dataclass(frozen=True)
class RangeConfig:
    sensor_id: int
    max_range_cm: float


@dataclass(frozen=True)
class LightConfig:
    source: str
    name: str
    max_value: float
    presence_timeout_s: float


@dataclass(frozen=True)
class SensorsConfig:
    battery: BatteryConfig
    range: RangeConfig
    light: LightConfig


@dataclass(frozen=True)
class MotionConfig:
    step_s: float
    stop_s: float
    wheel_diameter_m: float
    speed_rpm: tuple[float, ...]
    zone0_cm: float
    look_ahead: bool

    def speed_m_s(self, level: int) -> float:
        """Table VI: speed level -> wheel RPM -> ground speed (m/s) for this wheel."""
        return self.speed_rpm[level] / 60.0 * math.pi * self.wheel_diameter_m


@dataclass(frozen=True)
class GoalConfig:
    light_threshold: float


@dataclass(frozen=True)
class RunConfig:
    seed: int
    max_updates: int
    save_every_updates: int
    run_index: int
    disarm_at_end: bool
    retake_guided: bool


@dataclass(frozen=True)
class WatchdogConfig:
    stall_timeout_s: float


@dataclass(frozen=True)
class CheckConfig:
    ready_timeout_s: float
    light_change_min: float
    rover_versions: tuple[str, ...]


@dataclass(frozen=True)
class CompanionConfig:
    link: LinkConfig
    identity: IdentityConfig
    heartbeat: HeartbeatConfig
    streams: dict[str, float]
    command: CommandConfig
    ready: ReadyConfig
    steering: SteeringConfig
    head: HeadConfig
    sensors: SensorsConfig
    motion: MotionConfig
    goal: GoalConfig
    run: RunConfig
    watchdog: WatchdogConfig
    check: CheckConfig
    humaq: dict[str, Any]
    source: str = "defaults"  # where the overlay came from (for messages and run.json)
    raw: dict[str, Any] | None = None  # the merged TOML tables (written to config.toml)


# Field constraints beyond the type: value checks that give actionable messages.
_CHOICES = {
    "steering.method": ("attitude", "position"),
    "sensors.battery.source": ("auto", "sys_status", "battery_status"),
    "sensors.light.source": ("named_value_float",),
}
_NONNEGATIVE_INTS = {"run.max_updates", "run.run_index", "run.seed", "link.signing.link_id"}


def default_table() -> dict[str, Any]:
    """The embedded defaults as a plain TOML table."""
    text = resources.files("companion").joinpath(DEFAULTS_NAME).read_text()
    return tomllib.loads(text)


def load_config(
    path: str | Path | None = None, overrides: dict[str, Any] | None = None
) -> CompanionConfig:
    """Defaults, overlaid by the TOML file at `path`, overlaid by `overrides` (nested dict)."""
    table = default_table()
    source = "defaults"
    if path is not None:
        p = Path(path)
        try:
            user = tomllib.loads(p.read_text())
        except FileNotFoundError:
            raise ConfigError(f"{p}: config file not found") from None
        except tomllib.TOMLDecodeError as exc:
            raise ConfigError(f"{p}: not valid TOML ({exc})") from None
        _overlay(table, user, str(p), "")
        source = str(p)
    if overrides:
        _overlay(table, overrides, "overrides", "")
    return config_from_table(table, source)


def config_from_table(table: dict[str, Any], source: str = "table") -> CompanionConfig:
    """Type-check a complete (merged) table into a CompanionConfig."""
    values = _build(CompanionConfig, table, source, "", skip={"source", "raw"})
    cfg = CompanionConfig(**values, source=source, raw=copy.deepcopy(table))
    _check(cfg, source)
    return cfg


def with_overrides(cfg: CompanionConfig, overrides: dict[str, Any]) -> CompanionConfig:
    """A copy of `cfg` with nested `overrides` applied (e.g. the mission's goal threshold)."""
    table = copy.deepcopy(cfg.raw or {})
    _overlay(table, overrides, "overrides", "")
    return config_from_table(table, cfg.source)


def _overlay(base: dict[str, Any], user: dict[str, Any], source: str, prefix: str) -> None:
    for key, value in user.items():
        name = f"{prefix}{key}"
        free_form = prefix.startswith(("humaq.", "streams."))  # open tables
        if key not in base and not free_form:
            known = ", ".join(sorted(base)) or "none"
            raise ConfigError(f"{source}: unknown field {name!r} (known here: {known})")
        if isinstance(value, dict) and isinstance(base.get(key), dict):
            _overlay(base[key], value, source, f"{name}.")
        else:
            base[key] = value


def _build(
    cls: type, table: Any, source: str, prefix: str, skip: AbstractSet[str] = frozenset()
) -> dict:
    if not isinstance(table, dict):
        raise ConfigError(
            f"{source}: field {prefix.rstrip('.')!r}: expected a table, got {table!r}"
        )
    hints = typing.get_type_hints(cls)
    out: dict[str, Any] = {}
    for f in fields(cls):
        if f.name in skip:
            continue
        name = f"{prefix}{f.name}"
        if f.name not in table:
            raise ConfigError(f"{source}: missing field {name!r}")
        out[f.name] = _coerce(hints[f.name], table[f.name], source, name)
    return out


def _coerce(hint: Any, value: Any, source: str, name: str) -> Any:
    if isinstance(hint, type) and is_dataclass(hint):
        return hint(**_build(hint, value, source, f"{name}."))
    origin = typing.get_origin(hint)
    if origin is tuple:
        (item,) = (a for a in typing.get_args(hint) if a is not Ellipsis)
        if not isinstance(value, list):
            raise ConfigError(f"{source}: field {name!r}: expected a list, got {value!r}")
        return tuple(_coerce(item, v, source, f"{name}[{i}]") for i, v in enumerate(value))
    if origin is dict:
        if not isinstance(value, dict):
            raise ConfigError(f"{source}: field {name!r}: expected a table, got {value!r}")
        if typing.get_args(hint)[1] is float:
            return {k: _coerce(float, v, source, f"{name}.{k}") for k, v in value.items()}
        return dict(value)
    if hint is bool:
        if not isinstance(value, bool):
            raise ConfigError(f"{source}: field {name!r}: expected true/false, got {value!r}")
        return value
    if hint is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise ConfigError(f"{source}: field {name!r}: expected an integer, got {value!r}")
        return value
    if hint is float:
        if isinstance(value, bool) or not isinstance(value, int | float):
            raise ConfigError(f"{source}: field {name!r}: expected a number, got {value!r}")
        if not math.isfinite(value):
            raise ConfigError(f"{source}: field {name!r}: expected a finite number, got {value}")
        return float(value)
    if hint is str:
        if not isinstance(value, str):
            raise ConfigError(f"{source}: field {name!r}: expected a string, got {value!r}")
        return value
    if isinstance(hint, types.UnionType):  # pragma: no cover - no such fields today
        return value
    raise TypeError(f"config field {name}: unsupported type {hint}")


def _check(cfg: CompanionConfig, source: str) -> None:
    def bad(name: str, expected: str, seen: Any) -> ConfigError:
        return ConfigError(f"{source}: field {name!r}: expected {expected}, got {seen!r}")

    for name, allowed in _CHOICES.items():
        value = _get(cfg, name)
        if value not in allowed:
            raise bad(name, "one of " + ", ".join(allowed), value)
    for name in _NONNEGATIVE_INTS:
        if _get(cfg, name) < 0:
            raise bad(name, ">= 0", _get(cfg, name))
    if len(cfg.head.pwm_us) != 8:
        raise bad("head.pwm_us", "8 PWM values (one per sector)", list(cfg.head.pwm_us))
    if len(cfg.motion.speed_rpm) != 5:
        raise bad("motion.speed_rpm", "5 RPM values (Table VI levels 0..4)", cfg.motion.speed_rpm)
    if not 2.0 <= cfg.steering.keepalive_hz <= 10.0:
        raise bad(
            "steering.keepalive_hz", "2..10 Hz (GUIDED stops after 3 s)", cfg.steering.keepalive_hz
        )
    if cfg.identity.sysid == 255 or (cfg.identity.sysid, cfg.identity.compid) == (
        cfg.identity.autopilot_sysid,
        cfg.identity.autopilot_compid,
    ):
        raise bad(
            "identity",
            "the vehicle's sysid with compid 191 (not 255, not the autopilot's id)",
            (cfg.identity.sysid, cfg.identity.compid),
        )
    b = cfg.sensors.battery
    if not b.critical_v < b.low_v:
        raise bad("sensors.battery.critical_v", f"< low_v ({b.low_v})", b.critical_v)
    for name in (
        "motion.step_s",
        "motion.wheel_diameter_m",
        "head.slew_deg_s",
        "heartbeat.rate_hz",
        "link.poll_s",
        "command.ack_timeout_s",
        "sensors.range.max_range_cm",
    ):
        if _get(cfg, name) <= 0:
            raise bad(name, "> 0", _get(cfg, name))
    if cfg.watchdog.stall_timeout_s < 0:
        raise bad("watchdog.stall_timeout_s", ">= 0 (0 = off)", cfg.watchdog.stall_timeout_s)
    from pymavlink.dialects.v20 import ardupilotmega as mavlink

    for msg_name in cfg.streams:
        if not hasattr(mavlink, f"MAVLINK_MSG_ID_{msg_name}"):
            raise bad(f"streams.{msg_name}", "a MAVLink message name (e.g. ATTITUDE)", msg_name)


def _get(cfg: Any, dotted: str) -> Any:
    for part in dotted.split("."):
        cfg = getattr(cfg, part)
    return cfg


def dump_toml(table: dict[str, Any]) -> str:
    """Write a merged table back as TOML (config.toml of the run record)."""
    lines: list[str] = []

    def emit(tbl: dict[str, Any], prefix: str) -> None:
        scalars = {k: v for k, v in tbl.items() if not isinstance(v, dict)}
        subs = {k: v for k, v in tbl.items() if isinstance(v, dict)}
        if prefix and (scalars or not subs):
            lines.append(f"[{prefix}]")
        for k, v in scalars.items():
            lines.append(f"{_key(k)} = {_value(v)}")
        if scalars:
            lines.append("")
        for k, v in subs.items():
            emit(v, f"{prefix}.{_key(k)}" if prefix else _key(k))

    emit(table, "")
    return "\n".join(lines) + "\n"


def _key(k: str) -> str:
    return k if k.replace("_", "").replace("-", "").isalnum() else f'"{k}"'


def _value(v: Any) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int | float):
        return repr(v)
    if isinstance(v, str):
        return '"' + v.replace("\\", "\\\\").replace('"', '\\"') + '"'
    if isinstance(v, list):
        return "[" + ", ".join(_value(x) for x in v) + "]"
    raise ConfigError(f"cannot write {v!r} to TOML")
