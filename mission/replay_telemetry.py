"""What a tlog says on its own: telemetry series, modes, head commands and the sweeps they made.

This needs no configuration, tables or seed, so it works on any tlog (MAVProxy's, a
pymavlink received-only log) and gives the plots and the report their raw material even when
the companion's controller cannot be re-run. Vehicle time is the autopilot's time_boot_ms; a
message without it (a command the companion sent) takes the last vehicle time seen before it.
"""

from __future__ import annotations

import math
from collections import Counter
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field

from pymavlink import mavextra, mavutil
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from mission.tlog_reader import TlogRecord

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
    range_sensor_id: int  # DISTANCE_SENSOR id of the head's rangefinder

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
    counts_in: Counter[str] = field(default_factory=Counter)
    counts_out: Counter[str] = field(default_factory=Counter)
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


def extract(
    records: Iterable[TlogRecord],
    head: HeadSettings,
    companion: tuple[int, int],
    autopilot: tuple[int, int] = (1, 1),
) -> Telemetry:
    """Telemetry of a log: autopilot messages are incoming, `companion`'s are outgoing."""
    tel = Telemetry()
    sweeps = _SweepBuilder(head)
    t = 0.0
    origin: tuple[float, float] | None = None
    have_local = False
    last_mode: tuple[str, bool] | None = None
    for rec in records:
        msg = rec.message
        mtype = msg.get_type()
        if rec.source == companion:
            tel.outgoing += 1
            tel.counts_out[mtype] += 1
            if mtype == "COMMAND_LONG" and msg.command == mavlink.MAV_CMD_DO_SET_SERVO:
                if int(msg.param1) == head.servo:
                    tel.servo_commands.append((t, int(msg.param2)))
                    sweeps.command(msg.param2)
            elif mtype in ("SET_ATTITUDE_TARGET", "SET_POSITION_TARGET_LOCAL_NED"):
                tel.setpoints.append((t, mtype))
            continue
        if rec.source != autopilot:
            tel.other_sources += 1
            continue
        tel.incoming += 1
        tel.counts_in[mtype] += 1
        boot_ms = getattr(msg, "time_boot_ms", None)
        if boot_ms is not None:
            t = boot_ms / _MS_PER_S
            tel.first_time_s = t if tel.first_time_s is None else tel.first_time_s
            tel.last_time_s = t
        if mtype == "LOCAL_POSITION_NED":
            if not have_local:
                tel.positions.clear()  # the world frame wins over the GPS-derived one
                have_local = True
            tel.positions.append((t, msg.x, msg.y))
            tel.positions_source = mtype
        elif mtype == "GLOBAL_POSITION_INT":
            if msg.hdg != _UNKNOWN_MV:
                tel.headings.append((t, msg.hdg / _CDEG_PER_DEG))
            if not have_local and (msg.lat or msg.lon):
                lat, lon = msg.lat * 1e-7, msg.lon * 1e-7
                origin = origin or (lat, lon)
                tel.positions.append((t, *_local_xy(origin[0], origin[1], lat, lon)))
                tel.positions_source = mtype
        elif mtype == "HEARTBEAT":
            state = (
                _MODE_NAMES.get(msg.custom_mode, f"MODE{msg.custom_mode}"),
                bool(msg.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED),
            )
            if state != last_mode:
                tel.modes.append((t, *state))
                last_mode = state
        elif mtype == "SYS_STATUS" and msg.voltage_battery not in (0, _UNKNOWN_MV):
            tel.battery_v.append((t, msg.voltage_battery / _MV_PER_V))
        elif mtype == "NAMED_VALUE_FLOAT":
            name = msg.name.decode() if isinstance(msg.name, bytes) else msg.name
            if name.rstrip("\x00") == head.light_name:
                tel.light.append((t, float(msg.value)))
                sweeps.light(t, float(msg.value))
        elif mtype == "DISTANCE_SENSOR" and msg.id == head.range_sensor_id:
            tel.range_cm.append((t, float(msg.current_distance)))
            sweeps.range(t, float(msg.current_distance))
        elif mtype == "COMMAND_ACK":
            tel.acks[(msg.command, msg.result)] += 1
        elif mtype == "STATUSTEXT":
            text = msg.text.decode() if isinstance(msg.text, bytes) else msg.text
            tel.statustext.append((t, text.rstrip("\x00")))
    sweeps.finish()
    tel.sweeps = sweeps.sweeps
    return tel


def summary_lines(tel: Telemetry, top: Sequence[str] = ()) -> list[str]:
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
    for name in top:
        lines.append(f"{name}: {tel.counts_in.get(name, 0)} in, {tel.counts_out.get(name, 0)} out")
    return lines
