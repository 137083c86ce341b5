"""What a tlog says on its own: telemetry series, modes, head commands and the sweeps they made.

This needs no configuration, tables or seed, so it works on any tlog (MAVProxy's, a
pymavlink received-only log) and gives the plots and the report their raw material even when
the companion's controller cannot be re-run. Vehicle time is the autopilot's time_boot_ms; a
message without it (a command the companion sent) takes the last vehicle time seen before it.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterable, Iterator
from dataclasses import dataclass, field
from typing import Any

from pymavlink import mavextra, mavutil
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from companion.config import CompanionConfig
from companion.sensors import Rangefinder
from mission.replay.tlog import TlogRecord

UINT16_MAX = 65535  # SYS_STATUS voltage unknown
MODE_NAMES = mavutil.mode_mapping_bynumber(mavlink.MAV_TYPE_GROUND_ROVER)
SETPOINTS = ("SET_ATTITUDE_TARGET", "SET_POSITION_TARGET_LOCAL_NED")


@dataclass(frozen=True)
class PassiveSweep:
    """A head sweep as seen in the log: per sector the last light/range sample before the
    head was commanded on (None where no sample arrived)."""

    light: tuple[float | None, ...]
    range_cm: tuple[float | None, ...]
    order: tuple[int, ...]  # sectors in the order the head visited them
    time_s: float  # vehicle time of the last sample


@dataclass
class Telemetry:
    """Series from one log, each as (vehicle time s, value...) tuples."""

    incoming: int = 0
    outgoing: int = 0
    other_sources: int = 0
    positions: list[tuple[float, float, float]] = field(default_factory=list)  # t, x N, y E
    positions_source: str = ""  # LOCAL_POSITION_NED (world frame) or GLOBAL_POSITION_INT
    modes: list[tuple[float, str, bool]] = field(default_factory=list)  # changes: t, mode, armed
    battery_v: list[tuple[float, float]] = field(default_factory=list)
    light: list[tuple[float, float]] = field(default_factory=list)
    range_cm: list[tuple[float, float]] = field(default_factory=list)
    servo_commands: list[tuple[float, int]] = field(default_factory=list)  # t, pwm
    setpoints: list[tuple[float, str]] = field(default_factory=list)  # t, message type
    sweeps: list[PassiveSweep] = field(default_factory=list)
    first_time_s: float | None = None
    last_time_s: float | None = None

    @property
    def duration_s(self) -> float:
        if self.first_time_s is None or self.last_time_s is None:
            return 0.0
        return self.last_time_s - self.first_time_s


def _local_xy(lat0: float, lon0: float, lat: float, lon: float) -> tuple[float, float]:
    """Metres north and east of (lat0, lon0), from pymavlink's great-circle distance."""
    north = math.copysign(mavextra.distance_lat_lon(lat0, lon0, lat, lon0), lat - lat0)
    east = math.copysign(mavextra.distance_lat_lon(lat0, lon0, lat0, lon), lon - lon0)
    return north, east


def _text(value: str | bytes) -> str:
    return (value.decode() if isinstance(value, bytes) else value).rstrip("\x00")


class TelemetryBuilder:
    """Collects `Telemetry` one record at a time, so replay reads the log in one pass.

    Head commands and the samples that follow each are grouped into sweeps: a sweep ends
    when every sector has been commanded and the head is sent on."""

    def __init__(
        self, config: CompanionConfig, companion: tuple[int, int], autopilot: tuple[int, int]
    ) -> None:
        self.pwm_us = config.head.pwm_us
        self.servo = config.head.servo
        self.light_name = config.sensors.light.name
        self.companion, self.autopilot = companion, autopilot
        self.tel = Telemetry()
        self._t = 0.0
        self._origin: tuple[float, float] | None = None
        self._last_mode: tuple[str, bool] | None = None
        self._rangefinder = Rangefinder(config.sensors.range)  # the companion's own reading
        self._new_sweep()
        self._sector: int | None = None
        self._sample_t = 0.0  # vehicle time of the sweep's last sample
        self._incoming = {
            "NAMED_VALUE_FLOAT": self._named_value,
            "DISTANCE_SENSOR": self._distance,
            "LOCAL_POSITION_NED": self._local_position,
            "GLOBAL_POSITION_INT": self._global_position,
            "HEARTBEAT": self._heartbeat,
            "SYS_STATUS": self._sys_status,
        }

    def feed(
        self, records: Iterable[TlogRecord], keep: Callable[[Any], None] | None = None
    ) -> Iterator[Any]:
        """Take every record of `records` and yield the autopilot's messages as they come
        (replay hands them on to the controller); `keep` gets each message the companion sent.

        A record from both ids (the companion configured as the autopilot) counts as the
        companion's here and is still yielded, as replay's controller would get it."""
        tel = self.tel
        both = self.companion == self.autopilot
        for rec in records:
            msg = rec.message
            if rec.source == self.autopilot and not both:
                tel.incoming += 1
                boot_ms = getattr(msg, "time_boot_ms", None)
                if boot_ms is not None:
                    self._t = boot_ms / 1000.0
                    if tel.first_time_s is None:
                        tel.first_time_s = self._t
                handler = self._incoming.get(msg.get_type())
                if handler is not None:
                    handler(msg)
                yield msg
            elif rec.source == self.companion:
                self._outgoing(msg)
                if both:
                    yield msg
                elif keep is not None:
                    keep(msg)
            else:
                tel.other_sources += 1

    def finish(self) -> Telemetry:
        """The telemetry of everything fed, with the last sweep if it was complete."""
        if self.tel.first_time_s is not None:
            self.tel.last_time_s = self._t
        self._end_sweep()
        return self.tel

    # -- sweeps ----------------------------------------------------------------------------

    def _new_sweep(self) -> None:
        n = len(self.pwm_us)
        self._light: list[float | None] = [None] * n
        self._range: list[float | None] = [None] * n
        self._order: list[int] = []

    def _end_sweep(self) -> None:
        if len(set(self._order)) == len(self.pwm_us):
            sweep = PassiveSweep(tuple(self._light), tuple(self._range), tuple(self._order),
                                 self._sample_t)  # fmt: skip
            self.tel.sweeps.append(sweep)
            self._new_sweep()

    def _head_command(self, pwm: float) -> None:
        sector = min(range(len(self.pwm_us)), key=lambda k: abs(self.pwm_us[k] - pwm))
        self._end_sweep()
        if not self._order or self._order[-1] != sector:
            self._order.append(sector)
        self._sector = sector

    def _sample(self, series: list[float | None], value: float) -> None:
        if self._sector is not None:
            series[self._sector] = value
            self._sample_t = self._t

    # -- messages --------------------------------------------------------------------------

    def _outgoing(self, msg: Any) -> None:
        tel = self.tel
        tel.outgoing += 1
        mtype = msg.get_type()
        if mtype == "COMMAND_LONG" and msg.command == mavlink.MAV_CMD_DO_SET_SERVO:
            if int(msg.param1) == self.servo:
                tel.servo_commands.append((self._t, int(msg.param2)))
                self._head_command(msg.param2)
        elif mtype in SETPOINTS:
            tel.setpoints.append((self._t, mtype))

    def _named_value(self, msg: Any) -> None:
        if _text(msg.name) == self.light_name:
            self.tel.light.append((self._t, float(msg.value)))
            self._sample(self._light, float(msg.value))

    def _distance(self, msg: Any) -> None:
        before = self._rangefinder.latest
        self._rangefinder.on_distance_sensor(msg)
        sample = self._rangefinder.latest
        if sample is not None and sample is not before:
            self.tel.range_cm.append((self._t, sample.value))
            self._sample(self._range, sample.value)

    def _local_position(self, msg: Any) -> None:
        tel = self.tel
        if tel.positions_source != "LOCAL_POSITION_NED":
            tel.positions.clear()  # the world frame wins over the GPS-derived one
            tel.positions_source = "LOCAL_POSITION_NED"
        tel.positions.append((self._t, msg.x, msg.y))

    def _global_position(self, msg: Any) -> None:
        tel = self.tel
        if tel.positions_source != "LOCAL_POSITION_NED" and (msg.lat or msg.lon):
            lat, lon = msg.lat * 1e-7, msg.lon * 1e-7
            self._origin = self._origin or (lat, lon)
            tel.positions.append((self._t, *_local_xy(*self._origin, lat, lon)))
            tel.positions_source = "GLOBAL_POSITION_INT"

    def _heartbeat(self, msg: Any) -> None:
        state = (
            MODE_NAMES.get(msg.custom_mode, f"MODE{msg.custom_mode}"),
            bool(msg.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED),
        )
        if state != self._last_mode:
            self.tel.modes.append((self._t, *state))
            self._last_mode = state

    def _sys_status(self, msg: Any) -> None:
        if msg.voltage_battery not in (0, UINT16_MAX):
            self.tel.battery_v.append((self._t, msg.voltage_battery / 1000.0))


def summary_lines(tel: Telemetry) -> list[str]:
    """A few readable lines about the telemetry (for the replay report)."""
    lines = [
        f"messages: {tel.incoming} from the autopilot, {tel.outgoing} from the companion, "
        f"{tel.other_sources} from other systems",
        f"vehicle time: {tel.duration_s:.1f} s",
    ]
    if tel.modes:
        changes = ", ".join(f"{m}{' armed' if a else ''} @{t:.1f}s" for t, m, a in tel.modes)
        lines.append(f"modes: {changes}")
    if tel.battery_v:
        volts = [v for _, v in tel.battery_v]
        lines.append(f"battery: {max(volts):.2f} V -> {volts[-1]:.2f} V (min {min(volts):.2f} V)")
    for name, series, unit in (("light", tel.light, "counts"), ("range", tel.range_cm, "cm")):
        if series:
            values = [v for _, v in series]
            lines.append(f"{name}: {len(values)} samples, {min(values):.0f}..{max(values):.0f} "
                         f"{unit}")  # fmt: skip
    lines.append(
        f"head: {len(tel.servo_commands)} servo commands, {len(tel.sweeps)} full sweeps; "
        f"{len(tel.setpoints)} setpoints"
    )
    return lines
