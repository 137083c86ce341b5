"""Typed companion configuration: companion/defaults.toml overlaid by the user's TOML.

Every number the companion uses has a documented default in defaults.toml; the Sections below
only declare each table's types and valid ranges (a new key: one line there, one line here).
The [humaq] table is handed unchanged to the learning core's own loader.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Annotated, Any, Literal

import msgspec
from msgspec import Meta

import tomlconf
from tomlconf import Count, NonNegative, Positive, Section, check


class ConfigError(tomlconf.ConfigError):
    """A configuration file or value is wrong; the message says where and how."""


class SigningConfig(Section):
    key_file: str
    key_env: str
    reject_unsigned: bool
    link_id: Count


class ReconnectConfig(Section):
    enabled: bool
    attempts: int
    backoff_initial_s: float
    backoff_max_s: float
    resume: bool


class LinkConfig(Section):
    url: str
    connect_timeout_s: float
    link_loss_timeout_s: float
    poll_s: Positive
    clock_leap_s: float
    clock_leap_confirm: int
    signing: SigningConfig
    reconnect: ReconnectConfig


class IdentityConfig(Section):
    sysid: int
    compid: int
    autopilot_sysid: int
    autopilot_compid: int
    vehicle_type: int
    autopilot_type: int

    def __post_init__(self) -> None:
        ours, autopilot = (self.sysid, self.compid), (self.autopilot_sysid, self.autopilot_compid)
        expected = "the vehicle's sysid with compid 191 (not 255, not the autopilot's id)"
        check(self.sysid != 255 and ours != autopilot, "", expected, ours)


class HeartbeatConfig(Section):
    rate_hz: Positive


class CommandConfig(Section):
    ack_timeout_s: Positive
    retries: int
    confirm_timeout_s: float
    failure_text_s: float
    param_timeout_s: float
    param_retries: int


class ReadyConfig(Section):
    timeout_s: float
    require_ekf: bool
    require_position: bool


class SteeringConfig(Section):
    method: Literal["attitude", "position"]
    keepalive_hz: Annotated[float, Meta(ge=2.0, le=10.0)]  # GUIDED stops after 3 s without
    wp_speed_default_m_s: float
    turn_in_place: bool
    turn_tolerance_deg: float
    turn_timeout_s: float


class HeadConfig(Section):
    servo: int
    pwm_us: Annotated[tuple[int, ...], Meta(min_length=8, max_length=8)]  # one per sector
    slew_deg_s: Positive
    settle_s: float
    sample_timeout_s: float
    alternate: bool
    start_sweeps: Annotated[int, Meta(ge=1)]


class BatteryConfig(Section):
    source: Literal["auto", "sys_status", "battery_status"]
    battery_id: int
    process_noise_v2: float
    measurement_noise_v2: float
    low_v: float
    hysteresis_v: float
    critical_v: float
    min_valid_v: float
    max_valid_v: float

    def __post_init__(self) -> None:
        below = f"< low_v ({self.low_v})"
        check(self.critical_v < self.low_v, "critical_v", below, self.critical_v)


class RangeConfig(Section):
    sensor_id: int
    max_range_cm: Positive


class LightConfig(Section):
    source: Literal["named_value_float"]
    name: str
    max_value: float
    presence_timeout_s: float


class SensorsConfig(Section):
    battery: BatteryConfig
    range: RangeConfig
    light: LightConfig


class MotionConfig(Section):
    step_s: Positive
    stop_s: float
    wheel_diameter_m: Positive
    speed_rpm: Annotated[tuple[float, ...], Meta(min_length=5, max_length=5)]  # Table VI 0..4
    zone0_cm: float
    look_ahead: bool

    def speed_m_s(self, level: int) -> float:
        """Table VI: speed level -> wheel RPM -> ground speed (m/s) for this wheel."""
        return self.speed_rpm[level] / 60.0 * math.pi * self.wheel_diameter_m


class GoalConfig(Section):
    light_threshold: float


class RunConfig(Section):
    seed: Count
    max_updates: Count
    save_every_updates: int
    run_index: Count
    disarm_at_end: bool
    retake_guided: bool


class WatchdogConfig(Section):
    stall_timeout_s: NonNegative  # 0 = off


class CheckConfig(Section):
    ready_timeout_s: float
    light_change_min: float
    rover_versions: tuple[str, ...]


class CompanionTables(Section):
    """The tables of companion/defaults.toml."""

    link: LinkConfig
    identity: IdentityConfig
    heartbeat: HeartbeatConfig
    streams: dict[str, float]  # MAVLink message name -> Hz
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

    def __post_init__(self) -> None:
        from pymavlink.dialects.v20 import ardupilotmega as mavlink

        for name in self.streams:
            known = hasattr(mavlink, f"MAVLINK_MSG_ID_{name}")
            check(known, f"streams.{name}", "a MAVLink message name (e.g. ATTITUDE)", name)


class CompanionConfig(CompanionTables):
    """The companion's whole configuration, and where it came from."""

    source: str = "defaults"  # the user's file (for messages and run.json)


DEFAULTS = ("companion", "defaults.toml")


def load_config(
    path: str | Path | None = None, overrides: dict[str, Any] | None = None
) -> CompanionConfig:
    """Defaults, overlaid by the TOML file at `path`, overlaid by `overrides` (nested dict)."""
    tables = tomlconf.load(CompanionTables, DEFAULTS, path, overrides, ConfigError)
    return _with_source(tables, "defaults" if path is None else str(path))


def with_overrides(cfg: CompanionConfig, overrides: dict[str, Any]) -> CompanionConfig:
    """A copy of `cfg` with nested `overrides` applied (e.g. the mission's goal threshold)."""
    layers = [(cfg.source, to_table(cfg)), ("overrides", overrides)]
    return _with_source(tomlconf.build(CompanionTables, layers, ConfigError), cfg.source)


def _with_source(tables: CompanionTables, source: str) -> CompanionConfig:
    return CompanionConfig(**msgspec.structs.asdict(tables), source=source)


def to_table(cfg: CompanionConfig) -> dict[str, Any]:
    """The configuration as a plain TOML table (the run record's config.toml)."""
    table = tomlconf.to_table(cfg)
    del table["source"]
    return table
