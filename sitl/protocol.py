"""Incoming MAVLink: what ArduPilot Rover does with each message a client sends.

Routing (only packets for sysid 1 / compid 1, or broadcast, are obeyed), COMMAND_ACK for every
command, parameters, stream requests, TIMESYNC, signing setup and MAVLink FTP (refused at
once: sitl.ftp). The vehicle's own behaviour
(modes, arming, setpoints) is sitl.autopilot's; this module only decodes and dispatches.
"""

from __future__ import annotations

from pymavlink.dialects.v20 import ardupilotmega as mav

from mavwire import Packer
from sitl import ftp
from sitl.autopilot import UNSIGNED_ACCEPT_LIST, Autopilot
from sitl.link import Link
from sitl.state import VehicleState
from sitl.telemetry import Telemetry

SIGNING_EPOCH_UNIX_S = 1420070400  # MAVLink signing timestamps count from 2015-01-01

# replies packed straight from their fields (mavwire.Packer), as the telemetry is
COMMAND_ACK = Packer(mav.MAVLink_command_ack_message)
PARAM_VALUE = Packer(mav.MAVLink_param_value_message)
TIMESYNC = Packer(mav.MAVLink_timesync_message)
FILE_TRANSFER_PROTOCOL = Packer(mav.MAVLink_file_transfer_protocol_message)


class Protocol:
    """Dispatches decoded client messages to the autopilot, parameters and the link.

    `links` is the simulator's list of open links (parameter changes and signing setup
    reach every one of them)."""

    def __init__(
        self, sim: VehicleState, autopilot: Autopilot, telemetry: Telemetry, links: list[Link]
    ) -> None:
        self.sim = sim
        self.autopilot = autopilot
        self.telemetry = telemetry
        self.links = links
        cfg = sim.cfg.signing
        self.signing_key: bytes | None = bytes.fromhex(cfg.key_hex) if cfg.require else None

    def _for_us(self, target_system: int, target_component: int | None = None) -> bool:
        ident = self.sim.cfg.identity
        if target_system not in (0, ident.sysid):
            return False
        return target_component is None or target_component in (0, ident.compid)

    def handle(self, link: Link, m: mav.MAVLink_message) -> None:
        """One decoded message from `link`; replies go back on the same link."""
        mid = m.get_msgId()
        ap = self.autopilot
        if mid == mav.MAVLINK_MSG_ID_HEARTBEAT:
            ap.heartbeat_from(m.get_srcSystem())
        elif mid in (mav.MAVLINK_MSG_ID_COMMAND_LONG, mav.MAVLINK_MSG_ID_COMMAND_INT):
            if not self._for_us(m.target_system, m.target_component):
                return
            is_int = mid == mav.MAVLINK_MSG_ID_COMMAND_INT
            if is_int:
                p = (m.param1, m.param2, m.param3, m.param4, float(m.x), float(m.y), m.z)
            else:
                p = (m.param1, m.param2, m.param3, m.param4, m.param5, m.param6, m.param7)
            result = self._command(link, m.command, p, is_int)
            ack = COMMAND_ACK(m.command, result, 0, 0, m.get_srcSystem(), m.get_srcComponent())
            link.send(ack, self.sim.time_s)
        elif mid == mav.MAVLINK_MSG_ID_SET_ATTITUDE_TARGET:
            if self._for_us(m.target_system):
                ap.set_attitude_target(m)
        elif mid == mav.MAVLINK_MSG_ID_SET_POSITION_TARGET_LOCAL_NED:
            if self._for_us(m.target_system):
                ap.set_position_target_local_ned(m)
        elif mid == mav.MAVLINK_MSG_ID_SET_MODE:
            if (
                self._for_us(m.target_system)
                and m.base_mode & mav.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
            ):
                ap.set_mode(m.custom_mode)
        elif mid == mav.MAVLINK_MSG_ID_PARAM_REQUEST_READ:
            if self._for_us(m.target_system, m.target_component):
                key = m.param_index if m.param_index >= 0 else _text(m.param_id)
                self.send_param(link, key)
        elif mid == mav.MAVLINK_MSG_ID_PARAM_REQUEST_LIST:
            if self._for_us(m.target_system, m.target_component):
                link.param_queue.clear()
                link.param_queue.extend(range(len(self.sim.params)))
        elif mid == mav.MAVLINK_MSG_ID_PARAM_SET:
            if self._for_us(m.target_system, m.target_component):
                name = _text(m.param_id)
                if self.sim.params.set(name, m.param_value):
                    for other in self.links:  # ArduPilot announces a change on every link
                        self.send_param(other, name)
        elif mid == mav.MAVLINK_MSG_ID_REQUEST_DATA_STREAM:
            if self._for_us(m.target_system, m.target_component):
                rate = m.req_message_rate if m.start_stop else 0
                link.set_group_rate(m.req_stream_id, rate, self.sim.time_s)
        elif mid == mav.MAVLINK_MSG_ID_TIMESYNC:
            if m.tc1 == 0:
                now_ns = max(1, round(self.sim.time_s * 1e9))  # tc1 = 0 would read as a request
                link.send(TIMESYNC(now_ns, m.ts1), self.sim.time_s)
        elif mid == mav.MAVLINK_MSG_ID_SETUP_SIGNING:
            self._setup_signing(m)
        elif mid == mav.MAVLINK_MSG_ID_FILE_TRANSFER_PROTOCOL:
            self._ftp(link, m)

    def _ftp(self, link: Link, m: mav.MAVLink_file_transfer_protocol_message) -> None:
        """MAVLink FTP for us: answered at once (sitl.ftp), so a ground station's parameter
        download by FTP fails fast and falls back to PARAM_REQUEST_LIST."""
        if not self._for_us(m.target_system, m.target_component):
            return
        answer = ftp.reply(bytes(m.payload))
        if answer is not None:
            src = (m.get_srcSystem(), m.get_srcComponent())
            link.send(FILE_TRANSFER_PROTOCOL(0, *src, list(answer)), self.sim.time_s)

    def _setup_signing(self, m: mav.MAVLink_setup_signing_message) -> None:
        """SETUP_SIGNING: refused while armed; an all-zero key and timestamp turns it off."""
        if self.autopilot.armed or not self._for_us(m.target_system, m.target_component):
            return
        key = bytes(m.secret_key)
        if m.initial_timestamp == 0 and not any(key):
            self.signing_key = None
            for link in self.links:
                link.disable_signing()
            return
        self.signing_key = key
        for link in self.links:
            self.sign(link, key)
            link.mav.signing.timestamp = max(link.mav.signing.timestamp, m.initial_timestamp)

    def send_param(self, link: Link, key: str | int) -> None:
        """One PARAM_VALUE by name or index; silence for a parameter that does not exist."""
        entry = self.sim.params.entry(key)
        if entry is None:
            return  # ArduPilot stays silent about names it does not have
        name, value, ptype, index = entry
        msg = PARAM_VALUE(name.encode("ascii"), value, ptype, len(self.sim.params), index)
        link.send(msg, self.sim.time_s)

    # --- requests from commands ------------------------------------------------------------

    def _command(self, link: Link, cmd: int, p: tuple[float, ...], is_int: bool) -> int:
        """A command's MAV_RESULT: requests for messages are answered here (GCS_MAVLINK's
        part of ArduPilot), everything else is the vehicle's (sitl.autopilot)."""
        if cmd == mav.MAV_CMD_SET_MESSAGE_INTERVAL:
            return self.set_message_interval(link, int(p[0]), p[1])
        if cmd == mav.MAV_CMD_REQUEST_MESSAGE:
            return self.request_message(link, int(p[0]))
        if cmd == mav.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES:
            return self.request_message(link, mav.MAVLINK_MSG_ID_AUTOPILOT_VERSION)
        if cmd == mav.MAV_CMD_GET_HOME_POSITION:
            return self.request_message(link, mav.MAVLINK_MSG_ID_HOME_POSITION)
        return self.autopilot.command(cmd, p, is_int)

    def set_message_interval(self, link: Link, msgid: int, interval_us: float) -> int:
        """MAV_CMD_SET_MESSAGE_INTERVAL: -1 stops, 0 restores the default, else microseconds."""
        if msgid not in self.telemetry.builders:
            return mav.MAV_RESULT_DENIED  # no ap_message for it (e.g. NAMED_VALUE_FLOAT)
        if interval_us < 0:
            interval = 0.0
        elif interval_us == 0:
            interval = 1.0
        else:
            interval = interval_us / 1e6
        link.set_interval(msgid, interval, self.sim.time_s)
        return mav.MAV_RESULT_ACCEPTED

    def request_message(self, link: Link, msgid: int) -> int:
        """MAV_CMD_REQUEST_MESSAGE: one copy now; FAILED for messages ArduPilot cannot send."""
        if msgid == mav.MAVLINK_MSG_ID_PARAM_VALUE or msgid not in self.telemetry.builders:
            return mav.MAV_RESULT_FAILED
        if self.telemetry.build(msgid) is None:
            return mav.MAV_RESULT_FAILED
        link.requested.append(msgid)  # sent on the next tick, after the COMMAND_ACK
        return mav.MAV_RESULT_ACCEPTED

    # --- signing ---------------------------------------------------------------------------

    def _signing_timestamp(self) -> int:
        unix = self.sim.cfg.sim.epoch_unix_s + self.sim.time_s
        return round((unix - SIGNING_EPOCH_UNIX_S) * 100_000)  # 10 µs units

    def sign(self, link: Link, key: bytes) -> None:
        """Turn signing on for `link` (ArduPilot signs and checks on every channel)."""
        trust = self.sim.cfg.signing.link0_accepts_unsigned and link.index == 0
        link.enable_signing(key, self._signing_timestamp(), UNSIGNED_ACCEPT_LIST, trust)


def _text(field: str | bytes) -> str:
    """A MAVLink char[] field as str (pymavlink gives str or bytes depending on the path)."""
    if isinstance(field, bytes):
        field = field.decode("ascii", errors="replace")
    return field.split("\x00", 1)[0]
