"""ArduPilot's stream groups and the streams each new link starts with.

Rover 4.7 (libraries/GCS_MAVLink/GCS_MAVLink_Parameters.cpp) streams every message of a group
at the group's MAVn_* rate (Rover's defaults: 1 Hz, read at boot: @RebootRequired) until a
client asks otherwise (SET_MESSAGE_INTERVAL per message, REQUEST_DATA_STREAM per group).
The groups below hold the messages this simulator can build, in ArduPilot's order; with its
default parameters and a position estimate, real Rover 4.7 SITL sends exactly this set.

Two default sets (sitl/defaults.toml [streams] default_set):
- "ardupilot": everything above, what a ground station connecting to Rover sees;
- "companion": only the messages the companion reads, the set an in-process campaign run
  uses. Nobody else is on that link, and every message costs encode and decode time on the
  virtual clock; the companion asks for its own rates with SET_MESSAGE_INTERVAL either way.
"""

from __future__ import annotations

from typing import NamedTuple

from pymavlink.dialects.v20 import ardupilotmega as mav

from sitl.params import ParamStore

ARDUPILOT = "ardupilot"
COMPANION = "companion"
DEFAULT_SETS = (ARDUPILOT, COMPANION)
PHASE_STEP_S = 0.01  # the n-th message of a group is first due n x this after link open
HEARTBEAT_INTERVAL_S = 1.0  # GCS_MAVLINK sends HEARTBEAT at 1 Hz, whatever the rates
PARAM_PREFIX = "MAV1_"  # every link of the simulator starts from the first channel's


class Group(NamedTuple):
    """One ArduPilot stream group: its MAVn_ parameter suffix, REQUEST_DATA_STREAM id and
    messages (ArduPilot's order)."""

    param: str
    stream_id: int
    messages: tuple[int, ...]


GROUPS: tuple[Group, ...] = (
    Group("RAW_SENS", mav.MAV_DATA_STREAM_RAW_SENSORS, (
        mav.MAVLINK_MSG_ID_RAW_IMU, mav.MAVLINK_MSG_ID_SCALED_IMU2,
        mav.MAVLINK_MSG_ID_SCALED_IMU3, mav.MAVLINK_MSG_ID_SCALED_PRESSURE,
        mav.MAVLINK_MSG_ID_SCALED_PRESSURE2)),
    Group("EXT_STAT", mav.MAV_DATA_STREAM_EXTENDED_STATUS, (
        mav.MAVLINK_MSG_ID_SYS_STATUS, mav.MAVLINK_MSG_ID_POWER_STATUS,
        mav.MAVLINK_MSG_ID_MEMINFO, mav.MAVLINK_MSG_ID_MISSION_CURRENT,
        mav.MAVLINK_MSG_ID_GPS_RAW_INT)),
    Group("POSITION", mav.MAV_DATA_STREAM_POSITION, (
        mav.MAVLINK_MSG_ID_GLOBAL_POSITION_INT, mav.MAVLINK_MSG_ID_LOCAL_POSITION_NED)),
    Group("RC_CHAN", mav.MAV_DATA_STREAM_RC_CHANNELS, (
        mav.MAVLINK_MSG_ID_SERVO_OUTPUT_RAW, mav.MAVLINK_MSG_ID_RC_CHANNELS,
        mav.MAVLINK_MSG_ID_RC_CHANNELS_SCALED)),
    Group("EXTRA1", mav.MAV_DATA_STREAM_EXTRA1, (
        mav.MAVLINK_MSG_ID_ATTITUDE, mav.MAVLINK_MSG_ID_SIMSTATE, mav.MAVLINK_MSG_ID_AHRS2)),
    Group("EXTRA2", mav.MAV_DATA_STREAM_EXTRA2, (mav.MAVLINK_MSG_ID_VFR_HUD,)),
    Group("EXTRA3", mav.MAV_DATA_STREAM_EXTRA3, (
        mav.MAVLINK_MSG_ID_AHRS, mav.MAVLINK_MSG_ID_DISTANCE_SENSOR,
        mav.MAVLINK_MSG_ID_SYSTEM_TIME, mav.MAVLINK_MSG_ID_BATTERY_STATUS,
        mav.MAVLINK_MSG_ID_EKF_STATUS_REPORT, mav.MAVLINK_MSG_ID_VIBRATION,
        mav.MAVLINK_MSG_ID_RANGEFINDER)),
)  # fmt: skip

# the messages the companion reads (or logs) of the groups: its in-process default set
COMPANION_MESSAGES = frozenset({
    mav.MAVLINK_MSG_ID_SYS_STATUS, mav.MAVLINK_MSG_ID_GLOBAL_POSITION_INT,
    mav.MAVLINK_MSG_ID_LOCAL_POSITION_NED, mav.MAVLINK_MSG_ID_SERVO_OUTPUT_RAW,
    mav.MAVLINK_MSG_ID_ATTITUDE, mav.MAVLINK_MSG_ID_VFR_HUD,
    mav.MAVLINK_MSG_ID_DISTANCE_SENSOR, mav.MAVLINK_MSG_ID_SYSTEM_TIME,
    mav.MAVLINK_MSG_ID_BATTERY_STATUS, mav.MAVLINK_MSG_ID_EKF_STATUS_REPORT,
    mav.MAVLINK_MSG_ID_RANGEFINDER,
})  # fmt: skip
# sent only with a rangefinder configured (RNGFND1_TYPE != 0)
RANGEFINDER_MESSAGES = frozenset(
    {mav.MAVLINK_MSG_ID_DISTANCE_SENSOR, mav.MAVLINK_MSG_ID_RANGEFINDER}
)
GROUP_BY_STREAM_ID = {g.stream_id: g for g in GROUPS}


class Stream(NamedTuple):
    """A message a new link streams: every `interval_s`, first `phase_s` after it opens."""

    msgid: int
    interval_s: float
    phase_s: float


def default_streams(params: ParamStore, default_set: str) -> list[Stream]:
    """The streams a link opened now starts with, in the order they are served
    (`default_set` is one of DEFAULT_SETS, checked by sitl.config)."""
    rangefinder = "RNGFND1_TYPE" in params and params.get("RNGFND1_TYPE") != 0
    out = [Stream(mav.MAVLINK_MSG_ID_HEARTBEAT, HEARTBEAT_INTERVAL_S, 0.0)]
    for group in GROUPS:
        name = PARAM_PREFIX + group.param
        rate_hz = params.get(name) if name in params else 0.0
        if rate_hz <= 0:
            continue
        messages = [
            m for m in group.messages
            if (default_set == ARDUPILOT or m in COMPANION_MESSAGES)
            and (rangefinder or m not in RANGEFINDER_MESSAGES)
        ]  # fmt: skip
        for n, msgid in enumerate(messages, start=1):
            out.append(Stream(msgid, 1.0 / rate_hz, PHASE_STEP_S * n))
    return out
