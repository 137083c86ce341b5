"""Typed simulator configuration: sitl/defaults.toml, overlaid by user files and overrides.

One frozen dataclass per TOML section keeps every number in the defaults file (none in code)
and turns a typo in a user file into an error that names the key, instead of a silent default.
"""

from __future__ import annotations

import copy
import dataclasses
import itertools
import tomllib
from dataclasses import dataclass
from importlib import resources
from pathlib import Path
from typing import Any, get_type_hints


class ConfigError(ValueError):
    """A configuration file or override is wrong; the message names the key and the fix."""


@dataclass(frozen=True)
class SimSection:
    """[sim]: clock, EKF warm-up, home, links"""

    tick_s: float
    ekf_warmup_s: float
    home_lat_deg: float
    home_lon_deg: float
    home_alt_m: float
    epoch_unix_s: int
    max_links: int
    tx_buffer_bytes: int
    max_catchup_wall_s: float
    catchup_io_every_s: float


@dataclass(frozen=True)
class IdentitySection:
    """[identity]: the autopilot's MAVLink ids"""

    sysid: int
    compid: int


@dataclass(frozen=True)
class RoverSection:
    """[rover]: drive train and its controller"""

    frame: str
    body_radius_m: float
    contact_release_m: float
    max_speed_mps: float
    wheelbase_m: float
    max_steer_deg: float
    heading_gain_per_s: float
    heading_deadband_deg: float
    turn_accel_dps2: float


@dataclass(frozen=True)
class HeadSection:
    """[head]: the servo-driven sensor head"""

    servo_output: int
    pwm_at_zero_deg_us: float
    us_per_deg: float
    min_angle_deg: float
    max_angle_deg: float
    slew_dps: float


@dataclass(frozen=True)
class LightSensorSection:
    """[light_sensor]: the 10-bit light sensor and its Lua script"""

    name: str
    rate_hz: float
    max_counts: int
    window_half_angle_deg: float
    min_distance_m: float


@dataclass(frozen=True)
class RangefinderSection:
    """[rangefinder]: the ultrasonic RNGFND1"""

    instance: int
    sensor_type: int
    orientation: int
    min_cm: int
    max_cm: int
    beam_half_angle_deg: float
    beam_rays: int
    update_hz: float
    no_echo_cm: int


@dataclass(frozen=True)
class BatterySection:
    """[battery]: the LiPo pack"""

    cells: int
    ocv_curve: list
    capacity_mah: float
    internal_resistance_ohm: float
    idle_current_a: float
    drive_current_a_per_mps: float
    turn_current_a_per_dps: float
    servo_current_a: float
    initial_charge: float


@dataclass(frozen=True)
class ServosSection:
    """[servos]: SERVOn outputs and their default limits"""

    outputs: int
    default_min_us: int
    default_max_us: int
    default_trim_us: int


@dataclass(frozen=True)
class ArmingSection:
    """[arming]: injected pre-arm failure"""

    prearm_failure: str


@dataclass(frozen=True)
class SigningSection:
    """[signing]: MAVLink2 signing"""

    require: bool
    key_hex: str
    link0_accepts_unsigned: bool


@dataclass(frozen=True)
class FaultsSection:
    """[faults]: link fault injection"""

    drop_out: float
    drop_in: float
    corrupt_out: float
    corrupt_in: float
    delay_s: float
    disconnect_after_s: float
    outage_start_s: float
    outage_s: float


@dataclass(frozen=True)
class StreamsSection:
    """[streams]: what a link sends before any request (sitl.streams)"""

    default_set: str


@dataclass(frozen=True)
class SimConfig:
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

    def replace(self, **sections: Any) -> SimConfig:
        """A copy with whole sections replaced (e.g. `faults=FaultsSection(...)`)."""
        return dataclasses.replace(self, **sections)


_PROBABILITIES = ("drop_out", "drop_in", "corrupt_out", "corrupt_in")


def _coerce(value: Any, kind: type, where: str) -> Any:
    if kind is float and isinstance(value, int | float) and not isinstance(value, bool):
        return float(value)
    if kind is int and isinstance(value, int) and not isinstance(value, bool):
        return value
    if kind is bool and isinstance(value, bool):
        return value
    if kind is str and isinstance(value, str):
        return value
    if kind is list and _is_curve(value):
        return [[float(a), float(b)] for a, b in value]
    expected = "[[x, y], ...] with increasing x" if kind is list else kind.__name__
    raise ConfigError(f"{where}: expected {expected}, got {value!r}")


def _is_curve(value: Any) -> bool:
    """[[x, y], ...] with numbers and strictly increasing x (an interpolation table)."""
    if not isinstance(value, list) or len(value) < 2:
        return False
    for pt in value:
        if not (isinstance(pt, list) and len(pt) == 2):
            return False
        if any(isinstance(v, bool) or not isinstance(v, int | float) for v in pt):
            return False
    xs = [pt[0] for pt in value]
    return all(a < b for a, b in itertools.pairwise(xs))


def _build_section(cls: type, table: Any, where: str) -> Any:
    if not isinstance(table, dict):
        raise ConfigError(f"[{where}]: expected a table, got {table!r}")
    hints = get_type_hints(cls)
    names = {f.name for f in dataclasses.fields(cls)}
    unknown = sorted(set(table) - names)
    if unknown:
        raise ConfigError(f"[{where}]: unknown key(s) {unknown}; expected some of {sorted(names)}")
    missing = sorted(names - set(table))
    if missing:
        raise ConfigError(f"[{where}]: missing key(s) {missing}")
    return cls(**{k: _coerce(table[k], hints[k], f"{where}.{k}") for k in names})


def _validate(cfg: SimConfig) -> None:
    if cfg.sim.tick_s <= 0:
        raise ConfigError(f"sim.tick_s: expected > 0, got {cfg.sim.tick_s}")
    if cfg.sim.max_catchup_wall_s < 0:
        raise ConfigError(
            f"sim.max_catchup_wall_s: expected >= 0, got {cfg.sim.max_catchup_wall_s}"
        )
    if cfg.sim.catchup_io_every_s <= 0:
        raise ConfigError(f"sim.catchup_io_every_s: expected > 0, got {cfg.sim.catchup_io_every_s}")
    if cfg.streams.default_set not in ("ardupilot", "companion"):
        raise ConfigError(
            "streams.default_set: expected 'ardupilot' or 'companion', got "
            f"{cfg.streams.default_set!r}"
        )
    if cfg.rover.frame not in ("skid", "ackermann"):
        raise ConfigError(f"rover.frame: expected 'skid' or 'ackermann', got {cfg.rover.frame!r}")
    for name in _PROBABILITIES:
        p = getattr(cfg.faults, name)
        if not 0.0 <= p <= 1.0:
            raise ConfigError(f"faults.{name}: expected a probability in [0, 1], got {p}")
    key = cfg.signing.key_hex
    if key and (len(key) != 64 or any(c not in "0123456789abcdefABCDEF" for c in key)):
        raise ConfigError(f"signing.key_hex: expected 64 hex digits (32 bytes), got {key!r}")
    if cfg.signing.require and not key:
        raise ConfigError("signing.require = true needs signing.key_hex (or --signing-key-file)")
    if not 1 <= cfg.head.servo_output <= cfg.servos.outputs:
        raise ConfigError(
            f"head.servo_output: expected 1..{cfg.servos.outputs}, got {cfg.head.servo_output}"
        )
    if len(cfg.light_sensor.name) > 10:
        raise ConfigError(
            f"light_sensor.name: NAMED_VALUE_FLOAT names are <= 10 chars, got "
            f"{cfg.light_sensor.name!r}"
        )


def _merge(base: dict[str, Any], over: dict[str, Any], where: str) -> None:
    for key, value in over.items():
        if key not in base:
            raise ConfigError(
                f"{where}{key}: unknown section or key; expected one of {sorted(base)}"
            )
        if isinstance(base[key], dict) and key != "params":
            if not isinstance(value, dict):
                raise ConfigError(f"{where}{key}: expected a table, got {value!r}")
            _merge(base[key], value, f"{where}{key}.")
        elif key == "params":
            if not isinstance(value, dict):
                raise ConfigError(f"params: expected a table, got {value!r}")
            base[key].update(value)
        else:
            base[key] = value


def default_table() -> dict[str, Any]:
    """The parsed sitl/defaults.toml (a fresh copy each call)."""
    text = resources.files("sitl").joinpath("defaults.toml").read_text(encoding="utf-8")
    return tomllib.loads(text)


_DEFAULT_CACHE: dict[str, Any] = {}


def load_config(
    path: str | Path | None = None, overrides: dict[str, Any] | None = None
) -> SimConfig:
    """Defaults, then the TOML file at `path`, then `overrides` (same nested shape)."""
    if "table" not in _DEFAULT_CACHE:
        _DEFAULT_CACHE["table"] = default_table()
    table = copy.deepcopy(_DEFAULT_CACHE["table"])
    if path is not None:
        p = Path(path)
        try:
            user = tomllib.loads(p.read_text(encoding="utf-8"))
        except FileNotFoundError as exc:
            raise ConfigError(f"{p}: no such configuration file") from exc
        except tomllib.TOMLDecodeError as exc:
            raise ConfigError(f"{p}: not valid TOML ({exc})") from exc
        _merge(table, user, f"{p}: ")
    if overrides:
        _merge(table, overrides, "override ")
    try:
        sections = {}
        hints = get_type_hints(SimConfig)
        for f in dataclasses.fields(SimConfig):
            if f.name == "params":
                continue
            sections[f.name] = _build_section(hints[f.name], table.get(f.name), f.name)
        params = table.get("params", {})
        for name, value in params.items():
            if isinstance(value, bool) or not isinstance(value, int | float):
                raise ConfigError(f"params.{name}: expected a number, got {value!r}")
        cfg = SimConfig(params=dict(params), **sections)
        _validate(cfg)
    except ConfigError as exc:
        # a wrong value may come from the user's file: say which file (the defaults are
        # tested, so a bad value is the file's or an override's)
        if path is not None and not str(exc).startswith(str(path)):
            where = f"{path} (or an override)" if overrides else str(path)
            raise ConfigError(f"{where}: {exc}") from None
        raise
    return cfg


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
