"""The autopilot's parameter table, served with PARAM_REQUEST_READ / _LIST / PARAM_SET.

Only parameters the simulated behaviour depends on exist (ArduPilot answers an unknown name
with silence, and so does this). Names and units are Rover 4.7's: RNGFND1_MIN/MAX in metres
(4.5 had RNGFND1_MIN_CM/MAX_CM in centimetres); MAV_SYSID and MAV_GCS_SYSID (SYSID_THISMAV and
SYSID_MYGCS before 4.7); MAV1_* stream rates (SR0_* before 4.7).
"""

from __future__ import annotations

from pymavlink.dialects.v20 import ardupilotmega as mav

from sitl.config import ConfigError, SimConfig

_SERVO_SUFFIXES = ("FUNCTION", "MIN", "MAX", "TRIM")


class ParamStore:
    """Ordered name -> value with the wire type ArduPilot would report."""

    def __init__(self, cfg: SimConfig) -> None:
        table: dict[str, float | int] = {}
        s = cfg.servos
        defaults = {"FUNCTION": 0, "MIN": s.default_min_us, "MAX": s.default_max_us}
        defaults["TRIM"] = s.default_trim_us
        for n in range(1, s.outputs + 1):
            for suffix in _SERVO_SUFFIXES:
                table[f"SERVO{n}_{suffix}"] = defaults[suffix]
        if cfg.rover.frame == "ackermann":
            table["SERVO1_FUNCTION"] = 26  # GroundSteering
            table["SERVO3_FUNCTION"] = 70  # Throttle
        table.update(cfg.params)
        table["MAV_SYSID"] = cfg.identity.sysid
        self._values: dict[str, float] = {}
        self._types: dict[str, int] = {}
        for name, value in table.items():
            self._check_name(name)
            self._values[name] = float(value)
            self._types[name] = (
                mav.MAV_PARAM_TYPE_INT32 if isinstance(value, int) else mav.MAV_PARAM_TYPE_REAL32
            )
        self._names = list(self._values)
        self._index = {name: i for i, name in enumerate(self._names)}
        self.revision = 0  # counts the changes (a reader of a parameter knows to read it again)

    @staticmethod
    def _check_name(name: str) -> None:
        if not name or len(name) > 16 or not name.isascii():
            raise ConfigError(f"params: {name!r} is not a valid name (ASCII, 1..16 characters)")

    def __contains__(self, name: str) -> bool:
        return name in self._values

    def __len__(self) -> int:
        return len(self._names)

    def get(self, name: str) -> float:
        return self._values[name]

    def set(self, name: str, value: float) -> bool:
        """Set an existing parameter (False for an unknown name: ArduPilot ignores those)."""
        if name not in self._values:
            return False
        if self._types[name] != mav.MAV_PARAM_TYPE_REAL32:
            value = float(round(value))
        self._values[name] = float(value)
        self.revision += 1
        return True

    def entry(self, key: str | int) -> tuple[str, float, int, int] | None:
        """(name, value, type, index) by name or index; None when there is no such parameter."""
        if isinstance(key, int):
            if not 0 <= key < len(self._names):
                return None
            name = self._names[key]
        else:
            if key not in self._index:
                return None
            name = key
        return name, self._values[name], self._types[name], self._index[name]

    def names(self) -> list[str]:
        return list(self._names)
