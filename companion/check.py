"""The preflight a field engineer runs before a mission: every item at once, nothing armed.

`run_check` connects like a run does and looks at everything a run needs: the link and the
autopilot's heartbeat, the autopilot and its version, the parameters the companion depends
on (head servo function, rangefinder type and range, WP_SPEED), the light script's readings
arriving and following the head, the rangefinder streaming, the battery, the position
estimate and whether GUIDED could be taken. Each item is judged on its own, so one report
lists every problem, not only the first.

It changes nothing on the vehicle except the stream rates of its own link (the same
SET_MESSAGE_INTERVAL requests a run makes) and the head servo (one sweep through the sectors,
left at sector 0, where a run parks it): no mode change, no arming, no parameter set.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import asdict, dataclass, field
from typing import Any

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from companion.config import CompanionConfig, with_overrides
from companion.head import Head
from companion.humaq.types import N_SECTORS
from companion.link import Link, LinkError
from companion.sensors import Sensors
from companion.vehicle import (
    MODE_NAMES,
    CommandFailed,
    ConnectError,
    PreflightError,
    Vehicle,
    VehicleError,
    head_servo_problem,
    rangefinder_type_problem,
)

OK = "ok"
WARN = "warn"  # a run would start, but look at this
FAIL = "fail"  # a run would not start (or would be pointless)
SKIPPED = "skipped"  # not checked: an earlier item failed in a way that hides it

# the items after the link, in report order (all skipped when there is no autopilot)
AFTER_LINK = (
    "autopilot", "position", "parameters", "light", "rangefinder", "battery", "guided",
)  # fmt: skip
# AUTOPILOT_VERSION.flight_sw_version's last byte (FIRMWARE_VERSION_TYPE)
_RELEASE_TYPES = {0: "dev", 64: "alpha", 128: "beta", 192: "rc", 255: "official"}


@dataclass
class Item:
    """One line of the report."""

    name: str
    status: str
    detail: str


@dataclass
class CheckReport:
    """Every item, and what the check changed on the vehicle."""

    items: list[Item] = field(default_factory=list)
    changed: list[str] = field(default_factory=list)

    @property
    def ready(self) -> bool:
        """A run would start: nothing failed and nothing was left unchecked."""
        return all(i.status in (OK, WARN) for i in self.items)

    def add(self, name: str, status: str, detail: str) -> None:
        self.items.append(Item(name, status, detail))

    @classmethod
    def unreachable(cls, detail: str) -> CheckReport:
        """No autopilot on the link: the link fails and nothing else can be judged."""
        report = cls()
        report.add("link", FAIL, detail)
        for name in AFTER_LINK:
            report.add(name, SKIPPED, "no autopilot on the link")
        return report

    def to_json(self) -> dict[str, Any]:
        return {
            "ready": self.ready,
            "items": [asdict(i) for i in self.items],
            "changed": self.changed,
        }


def run_check(
    link: Link,
    config: CompanionConfig,
    *,
    wall_clock: Callable[[], float] = time.monotonic,
) -> CheckReport:
    """Check the vehicle behind `link`; never raises for a vehicle problem."""
    cfg = with_overrides(config, {"ready": {"timeout_s": config.check.ready_timeout_s}})
    report = CheckReport()
    vehicle = Vehicle(link, cfg, Sensors(cfg.sensors), wall_clock=wall_clock)
    checker = _Checker(vehicle, cfg, report)
    try:
        if not checker.link_and_heartbeat():
            return report
        checker.run()
    except LinkError as exc:  # the link went away part-way: the rest cannot be judged
        report.add("link", FAIL, f"link lost during the check: {exc}")
    return report


class _Checker:
    """The items in order; each records its verdict and lets the next one run."""

    def __init__(self, vehicle: Vehicle, cfg: CompanionConfig, report: CheckReport) -> None:
        self.v = vehicle
        self.cfg = cfg
        self.report = report

    def run(self) -> None:
        """Every item after the link, in report order."""
        self.streams()
        self.autopilot()
        self.position()
        servo_ok = self.parameters()
        self.sensors(servo_ok)
        self.battery()
        self.guided()

    # -- items ------------------------------------------------------------------------------

    def link_and_heartbeat(self) -> bool:
        """The autopilot's heartbeat; without it `report` becomes CheckReport.unreachable."""
        try:
            self.v.connect()
        except ConnectError as exc:
            unreachable = CheckReport.unreachable(str(exc))
            self.report.items[:] = unreachable.items
            return False
        hb = self.v.last["HEARTBEAT"]
        ident = self.cfg.identity
        armed = "armed" if self.v.armed else "disarmed"
        mode = MODE_NAMES.get(hb.custom_mode, str(hb.custom_mode))
        self.report.add(
            "link",
            OK,
            f"HEARTBEAT from {ident.autopilot_sysid}/{ident.autopilot_compid}: ground rover, "
            f"ArduPilot, mode {mode}, {armed}",
        )
        return True

    def streams(self) -> None:
        problems = self.v.request_streams()
        asked = ", ".join(f"{name} {hz:g} Hz" for name, hz in self.cfg.streams.items() if hz > 0)
        self.report.changed.append(f"stream rates of this link (SET_MESSAGE_INTERVAL): {asked}")
        if problems:
            self.report.add("streams", WARN, "; ".join(problems))

    def autopilot(self) -> None:
        v = self.v
        try:
            v.command_long(
                mavlink.MAV_CMD_REQUEST_MESSAGE,
                (mavlink.MAVLINK_MSG_ID_AUTOPILOT_VERSION,),
                what="REQUEST_MESSAGE AUTOPILOT_VERSION",
            )
        except CommandFailed as exc:
            self.report.add("autopilot", WARN, f"version unknown: {exc}")
            return
        if not v.wait_until(
            lambda: "AUTOPILOT_VERSION" in v.last, self.cfg.command.confirm_timeout_s
        ):
            self.report.add("autopilot", WARN, "version unknown: no AUTOPILOT_VERSION sent")
            return
        sw = v.last["AUTOPILOT_VERSION"].flight_sw_version
        major, minor, patch = sw >> 24 & 0xFF, sw >> 16 & 0xFF, sw >> 8 & 0xFF
        kind = _RELEASE_TYPES.get(sw & 0xFF, f"type {sw & 0xFF}")
        version = f"{major}.{minor}"
        text = f"ArduPilot Rover {major}.{minor}.{patch} ({kind})"
        if version in self.cfg.check.rover_versions:
            self.report.add("autopilot", OK, text)
        else:
            built = ", ".join(self.cfg.check.rover_versions)
            self.report.add("autopilot", WARN, f"{text}: the companion is built for {built}")

    def position(self) -> None:
        try:
            self.v.wait_ready()
        except PreflightError as exc:
            self.report.add("position", FAIL, str(exc))
            return
        gpi = self.v.last["GLOBAL_POSITION_INT"]
        self.report.add(
            "position",
            OK,
            f"estimate ready (EKF_STATUS_REPORT flags 0x{self.v.last['EKF_STATUS_REPORT'].flags:x}"
            f", lat {gpi.lat / 1e7:.7f} lon {gpi.lon / 1e7:.7f})",
        )

    def parameters(self) -> bool:
        """The head servo function, rangefinder type and range, WP_SPEED; True when the head
        servo can be commanded (the light and range checks move it)."""
        v, cfg = self.v, self.cfg
        found: list[str] = []
        problems: list[str] = []
        warnings: list[str] = []
        n = cfg.head.servo
        fn = v.read_param(f"SERVO{n}_FUNCTION")
        problem = head_servo_problem(n, fn, v.signing_hint())
        if problem is None:
            found.append(f"SERVO{n}_FUNCTION={fn:g}")
        else:
            problems.append(problem)
        inst = cfg.sensors.range.sensor_id + 1
        rtype = v.read_param(f"RNGFND{inst}_TYPE")
        if rtype is None:
            problems.append(f"RNGFND{inst}_TYPE: the vehicle did not answer PARAM_REQUEST_READ")
        else:
            found.append(f"RNGFND{inst}_TYPE={rtype:g}")
            bad_type = rangefinder_type_problem(inst, rtype)
            if bad_type is not None:
                problems.append(bad_type)
        max_cm = self._range_max_cm(inst, found)
        want = cfg.sensors.range.max_range_cm
        if max_cm is None:
            warnings.append(f"RNGFND{inst}_MAX (or _MAX_CM): not readable")
        elif max_cm < want:
            warnings.append(
                f"rangefinder reads up to {max_cm:g} cm, the companion's zones go to {want:g} cm "
                f"(sensors.range.max_range_cm): set RNGFND{inst}_MAX to {want / 100:g}"
            )
        wp = v.read_param("WP_SPEED")
        if wp is not None and wp > 0:
            found.append(f"WP_SPEED={wp:g}")
        else:
            default = cfg.steering.wp_speed_default_m_s
            warnings.append(
                f"WP_SPEED {'unreadable' if wp is None else f'is {wp:g}'}: thrust would be "
                f"scaled by steering.wp_speed_default_m_s = {default:g} m/s"
            )
        status = FAIL if problems else WARN if warnings else OK
        self.report.add("parameters", status, "; ".join([*problems, *warnings, ", ".join(found)]))
        return fn is not None and problem is None

    def _range_max_cm(self, inst: int, found: list[str]) -> float | None:
        """The rangefinder's range limit in cm: RNGFNDn_MAX (m, 4.6+) or RNGFNDn_MAX_CM (4.5)."""
        rmax = self.v.read_param(f"RNGFND{inst}_MAX")
        if rmax is not None:
            found.append(f"RNGFND{inst}_MAX={rmax:g}")
            return round(rmax * 100.0, 3)  # 2.55 m is 255 cm, not 254.99999999999997
        rmax_cm = self.v.read_param(f"RNGFND{inst}_MAX_CM")
        if rmax_cm is not None:
            found.append(f"RNGFND{inst}_MAX_CM={rmax_cm:g}")
        return rmax_cm

    def sensors(self, servo_ok: bool) -> None:
        """LIGHT arriving and following the head; DISTANCE_SENSOR streaming."""
        v, cfg = self.v, self.cfg
        light_cfg, sensors = cfg.sensors.light, v.sensors
        timeout = light_cfg.presence_timeout_s
        v.wait_until(
            lambda: (
                sensors.light.latest(v.time_s or 0.0) is not None
                and sensors.range.latest is not None
            ),
            timeout,
        )
        has_light = sensors.light.latest(v.time_s or 0.0) is not None
        has_range = sensors.range.latest is not None
        sweep = self._sweep(has_light) if servo_ok else None
        if not has_light:
            self.report.add(
                "light", FAIL,
                f"no NAMED_VALUE_FLOAT {light_cfg.name!r} within {timeout:g} s: is the light "
                "Lua script installed and SCR_ENABLE=1 (see companion/ardupilot)?",
            )  # fmt: skip
        elif sweep is None:
            self.report.add("light", WARN, "readings arrive; the head was not moved (see "
                            "parameters), so whether they follow it is unknown")  # fmt: skip
        else:
            self._judge_light(sweep)
        sensor_id = cfg.sensors.range.sensor_id
        if not has_range:
            self.report.add(
                "rangefinder", FAIL,
                f"no DISTANCE_SENSOR id {sensor_id} within {timeout:g} s although requested: "
                "check RNGFNDn_TYPE, the wiring and sensors.range.sensor_id",
            )  # fmt: skip
        else:
            latest = sensors.range.latest
            assert latest is not None
            self.report.add(
                "rangefinder", OK, f"DISTANCE_SENSOR id {sensor_id} streaming ({latest.value:g} cm)"
            )

    def _sweep(self, has_light: bool) -> list[float] | None:
        """Light per sector over one head sweep (the head is left at sector 0); None when the
        servo refused a command (reported under 'light')."""
        v = self.v
        head = Head(v, self.cfg.head)
        light: list[float] = []
        try:
            for sector in (*range(N_SECTORS), 0):
                settled = head.move_to(sector)
                v.sleep(max(0.0, settled - (v.time_s or 0.0)))
                if has_light and len(light) < N_SECTORS:
                    v.wait_until(
                        lambda s=settled: self._light_since(s), self.cfg.head.sample_timeout_s
                    )
                    lux = v.sensors.light.latest(v.time_s or 0.0)
                    light.append(lux.value if lux is not None else float("nan"))
                if v.async_failures:
                    raise CommandFailed(v.async_failures[-1])
        except (CommandFailed, VehicleError) as exc:
            self.report.add("head", FAIL, f"head servo {self.cfg.head.servo} refused: {exc}")
            return None
        finally:
            self.report.changed.append(
                f"head servo (SERVO{self.cfg.head.servo}): swept through sectors 0-7, left at "
                f"sector 0 ({self.cfg.head.pwm_us[0]} us)"
            )
        return light

    def _light_since(self, t_s: float) -> bool:
        lux = self.v.sensors.light.latest(self.v.time_s or 0.0)
        return lux is not None and lux.time_s >= t_s

    def _judge_light(self, light: list[float]) -> None:
        values = " ".join(f"{x:.0f}" for x in light)
        spread = max(light) - min(light) if light else 0.0
        need = self.cfg.check.light_change_min
        if spread >= need:
            self.report.add(
                "light", OK, f"LIGHT changes as the head moves: sectors 0-7 read {values}"
            )
        else:
            self.report.add(
                "light", FAIL,
                f"LIGHT does not change as the head moves: sectors 0-7 read {values} (spread "
                f"{spread:.1f} < check.light_change_min {need:g}): a frozen value; is the sensor "
                "on the pin the script reads (LGT_PIN), and is the script running?",
            )  # fmt: skip

    def battery(self) -> None:
        v, b_cfg = self.v, self.cfg.sensors.battery
        battery = v.sensors.battery
        v.wait_until(lambda: battery.voltage is not None, self.cfg.sensors.light.presence_timeout_s)
        volts = battery.voltage
        if volts is None:
            self.report.add("battery", WARN, "no battery voltage (SYS_STATUS / BATTERY_STATUS): "
                            "the Hunger agent cannot judge the battery")  # fmt: skip
        elif volts <= b_cfg.critical_v:
            self.report.add("battery", FAIL, f"{volts:.2f} V: at or below the critical "
                            f"{b_cfg.critical_v:g} V, a run would shut down at once")  # fmt: skip
        elif volts <= b_cfg.low_v:
            self.report.add("battery", WARN, f"{volts:.2f} V: below the Hunger threshold "
                            f"{b_cfg.low_v:g} V, the run may end early")  # fmt: skip
        else:
            self.report.add("battery", OK, f"{volts:.2f} V (low {b_cfg.low_v:g} V, critical "
                            f"{b_cfg.critical_v:g} V)")  # fmt: skip

    def guided(self) -> None:
        """GUIDED could be taken: Rover firmware (every build has GUIDED), no failsafe, and
        the pre-arm checks pass by SYS_STATUS. Nothing is switched or armed to find out."""
        v = self.v
        hb = v.last["HEARTBEAT"]
        status = v.last.get("SYS_STATUS")
        prearm = mavlink.MAV_SYS_STATUS_PREARM_CHECK
        problems: list[str] = []
        if hb.system_status == mavlink.MAV_STATE_CRITICAL:
            problems.append("the vehicle reports a failsafe (HEARTBEAT system_status CRITICAL)")
        if status is None:
            problems.append("no SYS_STATUS: pre-arm state unknown")
        elif status.onboard_control_sensors_present & prearm and not (
            status.onboard_control_sensors_health & prearm
        ):
            problems.append(
                "pre-arm checks fail (SYS_STATUS PREARM_CHECK unhealthy): arming would be "
                "refused; a ground station's arm attempt shows the PreArm: reasons"
            )
        if problems:
            self.report.add("guided", FAIL, "; ".join(problems))
        else:
            self.report.add(
                "guided", OK, "GUIDED available (Rover), pre-arm checks pass; not switched to"
            )
