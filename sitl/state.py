"""The simulated vehicle as its autopilot, telemetry and protocol see it.

Configuration and parameters, the drive train, head and battery, the clock, whether the
position estimate is up, the sensors' last readings, and the STATUSTEXTs waiting to go out.
sitl.simulator advances this state tick by tick; sitl.autopilot, sitl.telemetry and
sitl.protocol read and change it, and never need the simulator itself.
"""

from __future__ import annotations

import collections
import math

from pymavlink.dialects.v20 import ardupilotmega as mav

from sitl.config import ConfigError, SimConfig
from sitl.missions import Mission
from sitl.params import ParamStore
from sitl.vehicle import Battery, Head, RoverBody

# ArduPilot's Location scaling: metres per 1e-7 degree of latitude (AP_Math/location.h)
LOCATION_SCALING_FACTOR = 0.011131884502145034
STATUSTEXT_MAX_CHARS = 50  # MAVLink STATUSTEXT.text


class Geo:
    """Flat-earth conversion between local NED metres and lat/lon, as ArduPilot's Location."""

    def __init__(self, lat_deg: float, lon_deg: float, alt_m: float) -> None:
        self.lat_e7 = round(lat_deg * 1e7)
        self.lon_e7 = round(lon_deg * 1e7)
        self.alt_mm = round(alt_m * 1000)
        self._lon_scale = max(math.cos(math.radians(lat_deg)), 0.01)

    def to_global(self, x: float, y: float) -> tuple[int, int]:
        """Local NED metres -> (lat, lon) in 1e-7 degrees."""
        dlat = x / LOCATION_SCALING_FACTOR
        dlon = y / (LOCATION_SCALING_FACTOR * self._lon_scale)
        return self.lat_e7 + round(dlat), self.lon_e7 + round(dlon)

    def to_local(self, lat_deg: float, lon_deg: float) -> tuple[float, float]:
        """(lat, lon) in degrees -> local NED metres."""
        x = (lat_deg * 1e7 - self.lat_e7) * LOCATION_SCALING_FACTOR
        y = (lon_deg * 1e7 - self.lon_e7) * LOCATION_SCALING_FACTOR * self._lon_scale
        return x, y


class VehicleState:
    """One simulated rover at the start of `mission`: parameters from `cfg`, then `params`
    overrides (a name the parameter table does not have is a ConfigError)."""

    def __init__(
        self, cfg: SimConfig, mission: Mission, params: dict[str, float] | None = None
    ) -> None:
        self.cfg = cfg
        self.params = ParamStore(cfg)
        for name, value in (params or {}).items():
            if not self.params.set(name, float(value)):
                raise ConfigError(
                    f"param {name}: not a parameter of this simulator; expected one of "
                    f"{', '.join(self.params.names()[:8])}, ... (see sitl/defaults.toml [params])"
                )
        s = mission.start
        self.body = RoverBody(cfg.rover, s.x, s.y, s.heading_deg)
        self.head = Head(cfg.head)
        battery = cfg.battery
        if mission.battery_initial_charge is not None:
            battery = battery.replace(initial_charge=mission.battery_initial_charge)
        self.battery = Battery(battery)
        self.geo = Geo(cfg.sim.home_lat_deg, cfg.sim.home_lon_deg, cfg.sim.home_alt_m)
        self.time_s = 0.0  # simulated seconds since boot (time_boot_ms / 1000)
        self.ekf_ready = cfg.sim.ekf_warmup_s <= 0.0  # the position estimate has an origin
        self.light_counts = 0  # the light sensor's last reading
        self.range_cm: int | None = None  # the rangefinder's last reading (None: no echo)
        self.texts: collections.deque[mav.MAVLink_message] = collections.deque()

    def statustext(self, severity: int, text: str) -> None:
        """Queue a STATUSTEXT for every link that has sent something (ArduPilot's active
        channels). Like ArduPilot's statustext queue it goes out after the COMMAND_ACK of
        the command that caused it."""
        self.texts.append(
            mav.MAVLink_statustext_message(
                severity, text.encode("ascii")[:STATUSTEXT_MAX_CHARS], 0, 0
            )
        )
