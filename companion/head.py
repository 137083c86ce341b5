"""The servo-driven sensor head: one sweep of the 8 sectors -> a `Sweep`.

SERVO_OUTPUT_RAW reports the commanded PWM, not where the servo is, so the head waits a
modelled slew (angle moved / slew rate) plus a settle time, all in vehicle time, and then
takes only samples measured after that deadline. Sweeps alternate direction so the head
never swings back idle. The vehicle's keep-alive keeps the GUIDED setpoint alive throughout.
"""

from __future__ import annotations

from collections.abc import Sequence

from companion.config import HeadConfig
from companion.humaq.types import N_SECTORS, Sweep
from companion.sensors import Sample
from companion.vehicle import CommandFailed, Vehicle, VehicleError

SECTOR_DEG = 360.0 / N_SECTORS


class SensorTimeout(VehicleError):
    """No fresh light or range sample arrived after the head settled."""


def sector_angle_deg(sector: int) -> float:
    """Head angle of a sector, clockwise from the bow."""
    return sector * SECTOR_DEG


class Head:
    """Drives the head servo through the sectors and samples light and range."""

    def __init__(self, vehicle: Vehicle, config: HeadConfig) -> None:
        self.vehicle = vehicle
        self.config = config
        self.position: int | None = None  # last commanded sector (None = unknown)
        self._forward = True
        self._servo_verified = False
        # (sector, settled-at, light sample, range sample) of the last sweep: the evidence
        # that every reading was taken after the head had settled
        self.last_samples: list[tuple[int, float, Sample, Sample]] = []

    def slew_time_s(self, from_sector: int | None, to_sector: int) -> float:
        """Modelled time to turn the head; an unknown start assumes the farthest sector."""
        moved = (
            (N_SECTORS - 1) * SECTOR_DEG
            if from_sector is None
            else abs(sector_angle_deg(to_sector) - sector_angle_deg(from_sector))
        )
        return moved / self.config.slew_deg_s

    def order(self) -> Sequence[int]:
        """The sector order of the next sweep: from the end the head is at, so it never
        swings back idle (0..7, then 7..0); elsewhere the alternation continues."""
        if self.config.alternate and self.position in (0, N_SECTORS - 1):
            self._forward = self.position == 0
        return range(N_SECTORS) if self._forward else range(N_SECTORS - 1, -1, -1)

    def move_to(self, sector: int) -> float:
        """Command the head to `sector`; return the vehicle time at which it has settled."""
        v = self.vehicle
        # The first command is acknowledged synchronously so a servo conflict fails loudly;
        # later ones are checked in the background to keep the sweep short.
        v.set_servo(self.config.servo, self.config.pwm_us[sector], wait=not self._servo_verified)
        self._servo_verified = True
        start = v.time_s or 0.0
        settled = start + self.slew_time_s(self.position, sector) + self.config.settle_s
        self.position = sector
        return settled

    def sweep(self) -> Sweep:
        """One full sweep; raises SensorTimeout or CommandFailed with the cause."""
        v = self.vehicle
        light: list[float] = [0.0] * N_SECTORS
        range_cm: list[float] = [0.0] * N_SECTORS
        self.last_samples = []
        for sector in self.order():
            settled = self.move_to(sector)
            v.sleep(max(0.0, settled - (v.time_s or 0.0)))
            if v.async_failures:
                raise CommandFailed("head servo: " + v.async_failures[-1])
            lux, rng = self._fresh_samples(settled)
            light[sector] = lux.value
            range_cm[sector] = rng.value
            self.last_samples.append((sector, settled, lux, rng))
        self._forward = not self._forward if self.config.alternate else True
        return Sweep(tuple(light), tuple(range_cm), v.heading_deg(), v.time_s or 0.0)

    def _fresh_samples(self, not_before_s: float) -> tuple[Sample, Sample]:
        v, sensors = self.vehicle, self.vehicle.sensors

        def latest() -> tuple[Sample | None, Sample | None]:
            return sensors.light.latest(v.time_s or 0.0), sensors.range.latest

        def fresh() -> bool:
            return all(x is not None and x.time_s >= not_before_s for x in latest())

        if not v.wait_until(fresh, self.config.sample_timeout_s):
            lux, rng = latest()
            raise SensorTimeout(
                f"no fresh sample {self.config.sample_timeout_s} s after the head settled at "
                f"t={not_before_s:.2f} s: last light "
                f"{'never' if lux is None else f't={lux.time_s:.2f}'}, last range "
                f"{'never' if rng is None else f't={rng.time_s:.2f}'} (check the light script "
                "rate and the DISTANCE_SENSOR stream)"
            )
        lux, rng = latest()
        assert lux is not None and rng is not None
        return lux, rng
