"""What a tlog says on its own: telemetry series, modes, head commands and the sweeps they made.

This needs no configuration, tables or seed, so it works on any tlog (MAVProxy's, a
pymavlink received-only log) and gives the plots and the report their raw material even when
the companion's controller cannot be re-run. Vehicle time is the autopilot's time_boot_ms; a
message without it (a command the companion sent) takes the last vehicle time seen before it.
"""

from __future__ import annotations

import math
from collections import Counter
from collections.abc import Callable, Iterable, Iterator
from dataclasses import dataclass, field
from typing import Any

from pymavlink import mavextra, mavutil
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from companion.config import RangeConfig
from companion.sensors import Rangefinder
from mission.replay.tlog import TlogRecord

_MS_PER_S = 1000.0
_MV_PER_V = 1000.0
_UNKNOWN_MV = 65535  # UINT16_MAX: SYS_STATUS voltage / GLOBAL_POSITION_INT hdg unknown
_CDEG_PER_DEG = 100.0
_MODE_NAMES = mavutil.mode_mapping_bynumber(mavlink.MAV_TYPE_GROUND_ROVER)


@dataclass(frozen=True)
class HeadSettings:
    """Enough of the companion's configuration to read head and sensor traffic."""

    servo: int  # the head's servo output number (DO_SET_SERVO param1)
    pwm_us: tuple[int, ...]  # PWM per sector 0..7
    light_name: str  # NAMED_VALUE_FLOAT name of the light sensor
    rangefinder: RangeConfig  # the head's rangefinder (id, max range) as the companion has it

    def sector_of(self, pwm: float) -> int:
        """The sector whose calibrated PWM is nearest to `pwm`."""
        return min(range(len(self.pwm_us)), key=lambda k: abs(self.pwm_us[k] - pwm))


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
    headings: list[tuple[float, float]] = field(default_factory=list)
    modes: list[tuple[float, str, bool]] = field(default_factory=list)  # changes: t, mode, armed
    battery_v: list[tuple[float, float]] = field(default_factory=list)
    light: list[tuple[float, float]] = field(default_factory=list)
    range_cm: list[tuple[float, float]] = field(default_factory=list)
    servo_commands: list[tuple[float, int]] = field(default_factory=list)  # t, pwm
    setpoints: list[tuple[float, str]] = field(default_factory=list)  # t, message type
    acks: Counter[tuple[int, int]] = field(default_factory=Counter)  # (command, result)
    statustext: list[tuple[float, str]] = field(default_factory=list)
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


class _SweepBuilder:
    """Groups head commands and the samples that followed each into sweeps of 8 sectors."""

    def __init__(self, head: HeadSettings) -> None:
        self.head = head
        n = len(head.pwm_us)
        self._light: list[float | None] = [None] * n
        self._range: list[float | None] = [None] * n
        self._order: list[int] = []
        self._sector: int | None = None
        self._last_t = 0.0
        self.sweeps: list[PassiveSweep] = []

    def command(self, pwm: float) -> None:
        sector = self.head.sector_of(pwm)
        if self._order and len(set(self._order)) == len(self.head.pwm_us):
            self._emit()
        if not self._order or self._order[-1] != sector:
            self._order.append(sector)
        self._sector = sector

    def light(self, t: float, value: float) -> None:
        if self._sector is not None:
            self._light[self._sector] = value
            self._last_t = t

    def range(self, t: float, cm: float) -> None:
        if self._sector is not None:
            self._range[self._sector] = cm
            self._last_t = t

    def _emit(self) -> None:
        self.sweeps.append(
            PassiveSweep(tuple(self._light), tuple(self._range), tuple(self._order), self._last_t)
        )
        n = len(self.head.pwm_us)
        self._light, self._range, self._order = [None] * n, [None] * n, []

    def finish(self) -> None:
        if self._order and len(set(self._order)) == len(self.head.pwm_us):
            self._emit()


class TelemetryBuilder:
    """Collects `Telemetry` one record at a time, so replay reads the log in one pass."""

    def __init__(
        self, head: HeadSettings, companion: tuple[int, int], autopilot: tuple[int, int] = (1, 1)
    ) -> None:
        self.head = head
        self.companion = companion
        self.autopilot = autopilot
        self.tel = Telemetry()
        self._t = 0.0
        self._origin: tuple[float, float] | None = None
        self._have_local = False
        self._last_mode: tuple[str, bool] | None = None
        self._sweeps = _SweepBuilder(head)
        self._rangefinder = Rangefinder(head.rangefinder)  # the companion's own reading
        self._incoming = {
            "NAMED_VALUE_FLOAT": self._named_value,
            "DISTANCE_SENSOR": self._distance,
            "LOCAL_POSITION_NED": self._local_position,
            "GLOBAL_POSITION_INT": self._global_position,
            "HEARTBEAT": self._heartbeat,
            "SYS_STATUS": self._sys_status,
            "COMMAND_ACK": self._ack,
            "STATUSTEXT": self._statustext,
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
                    self._t = boot_ms / _MS_PER_S
                    if tel.first_time_s is None:
                        tel.first_time_s = self._t
                handler = self._incoming.get(msg.get_type())
                if handler is not None:
                    handler(msg)
                yield msg
            elif rec.source == self.companion:
                self.add_outgoing(msg)
                if both:
                    yield msg
                elif keep is not None:
                    keep(msg)
            else:
                tel.other_sources += 1

    def add_outgoing(self, msg: Any) -> None:
        """A message the companion sent."""
        tel = self.tel
        tel.outgoing += 1
        mtype = msg.get_type()
        if mtype == "COMMAND_LONG" and msg.command == mavlink.MAV_CMD_DO_SET_SERVO:
            if int(msg.param1) == self.head.servo:
                tel.servo_commands.append((self._t, int(msg.param2)))
                self._sweeps.command(msg.param2)
        elif mtype in ("SET_ATTITUDE_TARGET", "SET_POSITION_TARGET_LOCAL_NED"):
            tel.setpoints.append((self._t, mtype))

    def finish(self) -> Telemetry:
        """The telemetry of everything fed, with the last sweep if it was complete."""
        tel = self.tel
        if tel.first_time_s is not None:
            tel.last_time_s = self._t
        self._sweeps.finish()
        tel.sweeps.extend(self._sweeps.sweeps)
        return tel

    def _named_value(self, msg: Any) -> None:
        name = msg.name.decode() if isinstance(msg.name, bytes) else msg.name
        if name.rstrip("\x00") == self.head.light_name:
            value = float(msg.value)
            self.tel.light.append((self._t, value))
            self._sweeps.light(self._t, value)

    def _distance(self, msg: Any) -> None:
        before = self._rangefinder.latest
        self._rangefinder.on_distance_sensor(msg)
        sample = self._rangefinder.latest
        if sample is not None and sample is not before:
            self.tel.range_cm.append((self._t, sample.value))
            self._sweeps.range(self._t, sample.value)

    def _local_position(self, msg: Any) -> None:
        tel = self.tel
        if not self._have_local:
            tel.positions.clear()  # the world frame wins over the GPS-derived one
            self._have_local = True
        tel.positions.append((self._t, msg.x, msg.y))
        tel.positions_source = "LOCAL_POSITION_NED"

    def _global_position(self, msg: Any) -> None:
        tel = self.tel
        if msg.hdg != _UNKNOWN_MV:
            tel.headings.append((self._t, msg.hdg / _CDEG_PER_DEG))
        if not self._have_local and (msg.lat or msg.lon):
            lat, lon = msg.lat * 1e-7, msg.lon * 1e-7
            self._origin = self._origin or (lat, lon)
            tel.positions.append((self._t, *_local_xy(*self._origin, lat, lon)))
            tel.positions_source = "GLOBAL_POSITION_INT"

    def _heartbeat(self, msg: Any) -> None:
        state = (
            _MODE_NAMES.get(msg.custom_mode, f"MODE{msg.custom_mode}"),
            bool(msg.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED),
        )
        if state != self._last_mode:
            self.tel.modes.append((self._t, *state))
            self._last_mode = state

    def _sys_status(self, msg: Any) -> None:
        if msg.voltage_battery not in (0, _UNKNOWN_MV):
            self.tel.battery_v.append((self._t, msg.voltage_battery / _MV_PER_V))

    def _ack(self, msg: Any) -> None:
        self.tel.acks[(msg.command, msg.result)] += 1

    def _statustext(self, msg: Any) -> None:
        text = msg.text.decode() if isinstance(msg.text, bytes) else msg.text
        self.tel.statustext.append((self._t, text.rstrip("\x00")))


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
    if tel.light:
        values = [v for _, v in tel.light]
        lines.append(f"light: {len(values)} samples, {min(values):.0f}..{max(values):.0f} counts")
    if tel.range_cm:
        values = [v for _, v in tel.range_cm]
        lines.append(f"range: {len(values)} samples, {min(values):.0f}..{max(values):.0f} cm")
    lines.append(
        f"head: {len(tel.servo_commands)} servo commands, {len(tel.sweeps)} full sweeps; "
        f"{len(tel.setpoints)} setpoints"
    )
    return lines
