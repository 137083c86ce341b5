"""Typed simulator configuration: sitl/defaults.toml, overlaid by user files and overrides.

One frozen Section per TOML table keeps every number in the defaults file (none in code)
and turns a typo in a user file into an error that names the key, instead of a silent default.
"""

from __future__ import annotations

import string
import tomllib
from pathlib import Path
from typing import Annotated, Any, Literal

from msgspec import Meta

import tomlconf
from tomlconf import Fraction, NonNegative, Positive, Section, check, increasing


class ConfigError(tomlconf.ConfigError):
    """A configuration file or override is wrong; the message names the key and the fix."""


class SimSection(Section):  # [sim]: clock, EKF warm-up, home, links
    tick_s: Positive
    ekf_warmup_s: float
    home_lat_deg: float
    home_lon_deg: float
    home_alt_m: float
    epoch_unix_s: int
    max_links: int
    tx_buffer_bytes: int
    max_catchup_wall_s: NonNegative
    catchup_io_every_s: Positive


class IdentitySection(Section):  # [identity]: the autopilot's MAVLink ids
    sysid: int
    compid: int


class RoverSection(Section):  # [rover]: drive train and its controller
    frame: Literal["skid", "ackermann"]
    body_radius_m: float
    contact_release_m: float
    max_speed_mps: float
    wheelbase_m: float
    max_steer_deg: float
    heading_gain_per_s: float
    heading_deadband_deg: float
    turn_accel_dps2: float


class HeadSection(Section):  # [head]: the servo-driven sensor head
    servo_output: int
    pwm_at_zero_deg_us: float
    us_per_deg: float
    min_angle_deg: float
    max_angle_deg: float
    slew_dps: float


class LightSensorSection(Section):  # [light_sensor]: the 10-bit light sensor and its Lua script
    name: Annotated[str, Meta(max_length=10)]  # NAMED_VALUE_FLOAT names
    rate_hz: float
    max_counts: int
    window_half_angle_deg: float
    min_distance_m: float


class RangefinderSection(Section):  # [rangefinder]: the ultrasonic RNGFND1
    instance: int
    sensor_type: int
    orientation: int
    min_cm: int
    max_cm: int
    beam_half_angle_deg: float
    beam_rays: int
    update_hz: float
    no_echo_cm: int


class BatterySection(Section):  # [battery]: the LiPo pack
    cells: int
    ocv_curve: Annotated[list[tuple[float, float]], Meta(min_length=2)]  # [[soc, volts], ...]
    capacity_mah: float
    internal_resistance_ohm: float
    idle_current_a: float
    drive_current_a_per_mps: float
    turn_current_a_per_dps: float
    servo_current_a: float
    initial_charge: float

    def __post_init__(self) -> None:
        increasing("ocv_curve", [soc for soc, _ in self.ocv_curve])


class ServosSection(Section):  # [servos]: SERVOn outputs and their default limits
    outputs: int
    default_min_us: int
    default_max_us: int
    default_trim_us: int


class ArmingSection(Section):  # [arming]: injected pre-arm failure
    prearm_failure: str


class SigningSection(Section):  # [signing]: MAVLink2 signing
    require: bool
    key_hex: str
    link0_accepts_unsigned: bool

    def __post_init__(self) -> None:
        key = self.key_hex
        hex_ok = not key or (len(key) == 64 and all(c in string.hexdigits for c in key))
        check(hex_ok, "key_hex", '64 hex digits (32 bytes) or ""', key)
        needed = "64 hex digits when require = true (or --signing-key-file)"
        check(bool(key) or not self.require, "key_hex", needed, key)


class FaultsSection(Section):  # [faults]: link fault injection
    drop_out: Fraction
    drop_in: Fraction
    corrupt_out: Fraction
    corrupt_in: Fraction
    delay_s: float
    disconnect_after_s: float
    outage_start_s: float
    outage_s: float


class StreamsSection(Section):  # [streams]: what a link sends before any request (sitl.streams)
    default_set: Literal["ardupilot", "companion"]


class SimConfig(Section):
    """The whole simulator configuration; [params] are autopilot parameters."""

    sim: SimSection
    identity: IdentitySection
    rover: RoverSection
    head: HeadSection
    light_sensor: LightSensorSection
    rangefinder: RangefinderSection
    battery: BatterySection
    servos: ServosSection
    arming: ArmingSection
    signing: SigningSection
    faults: FaultsSection
    streams: StreamsSection
    params: dict[str, float | int]

    def __post_init__(self) -> None:
        outputs = self.servos.outputs
        servo = self.head.servo_output
        check(1 <= servo <= outputs, "head.servo_output", f"1..{outputs}", servo)


DEFAULTS = ("sitl", "defaults.toml")


def default_table() -> dict[str, Any]:
    """The parsed sitl/defaults.toml (a fresh copy each call)."""
    return tomlconf.packaged(*DEFAULTS)


def load_config(
    path: str | Path | None = None, overrides: dict[str, Any] | None = None
) -> SimConfig:
    """Defaults, then the TOML file at `path`, then `overrides` (same nested shape)."""
    return tomlconf.load(SimConfig, DEFAULTS, path, overrides, ConfigError)


def parse_assignment(text: str, what: str) -> tuple[str, str]:
    """Split 'NAME=VALUE' (CLI options); the error says which option was malformed."""
    name, sep, value = text.partition("=")
    if not sep or not name.strip():
        raise ConfigError(f"{what}: expected NAME=VALUE, got {text!r}")
    return name.strip(), value.strip()


def parse_scalar(text: str) -> bool | int | float | str:
    """A CLI value as TOML would read it (numbers, booleans), else the bare string."""
    try:
        return tomllib.loads(f"v = {text}")["v"]
    except tomllib.TOMLDecodeError:
        return text
