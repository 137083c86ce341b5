"""Nobody gets in: other systems on the link, MAVLink2 signing, the pilot's authority."""

from __future__ import annotations

import pytest

from tests.reliability.security import (
    PILOT_CASES,
    implausible_heartbeats,
    intruders,
    pilot_takes_over,
    signing,
)


def test_other_systems_packets_are_ignored_counted_and_change_nothing(tmp_path) -> None:
    run = intruders(tmp_path)
    assert run.safe, run.problems
    assert run.injected > 0 and run.ignored == run.injected  # every one, exactly
    assert run.end_reason == "update_limit" and run.updates == 6


def test_implausible_autopilot_heartbeats_are_refused_counted_and_not_obeyed(tmp_path) -> None:
    run = implausible_heartbeats(tmp_path)
    assert run.safe, run.problems
    assert run.injected > 0 and run.ignored == run.injected  # every one refused, counted
    assert run.end_reason == "update_limit" and run.updates == 6


def test_signing_a_wrong_key_gets_nothing_done(tmp_path) -> None:
    res = signing(tmp_path)
    assert res.safe, res.problems
    assert res.right_key_ok
    assert res.spoofed_injected > 0 and res.spoofed_rejected >= res.spoofed_injected
    assert res.wrong_key_returncode == res.unsigned_returncode == 3
    assert res.commands_from_wrong_keys == 0 and res.sim_rejected > 0
    assert not res.gcs_wrong_key_changed_mode


@pytest.mark.parametrize("case", PILOT_CASES)
def test_pilot_mode_change_stops_the_companion_and_it_retakes_only_if_configured(
    case: str, tmp_path
) -> None:
    run = pilot_takes_over(case, tmp_path)
    assert run.safe, run.problems
    assert run.retook_guided == case.endswith("retake_guided=true")
    assert run.late_setpoints == 0


class _Bytes:
    """A ByteTransport (docs/interfaces.md §1) that hands out queued bytes."""

    def __init__(self) -> None:
        self.chunks: list[bytes] = []

    def write(self, data: bytes) -> None:
        pass

    def read(self) -> bytes:
        return self.chunks.pop(0) if self.chunks else b""

    def wait(self, timeout_s: float) -> None:
        pass

    def close(self) -> None:
        pass


def test_one_forged_signed_packet_does_not_blind_the_companion_to_its_autopilot() -> None:
    import time

    from pymavlink.dialects.v20 import ardupilotmega as mavlink

    from companion.link import Signing, VirtualLink
    from tests.reliability.security import KEY, WRONG_KEY

    def encoder(key: bytes, ticks: int) -> mavlink.MAVLink:
        enc = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
        s = enc.signing
        s.secret_key, s.sign_outgoing, s.link_id, s.timestamp = key, True, 3, ticks
        return enc

    now = int((time.time() - 1420070400) * 100_000)
    hb = mavlink.MAVLink_heartbeat_message(10, 3, 0, 0, 4, 3)
    transport = _Bytes()
    link = VirtualLink(transport, signing=Signing(KEY, reject_unsigned=True))
    genuine = encoder(KEY, now + 10)
    transport.chunks = [
        bytes(hb.pack(genuine)),
        bytes(hb.pack(encoder(WRONG_KEY, now + 10**12))),  # no key needed, same stream
        bytes(hb.pack(genuine)),
    ]
    got = [link.recv(0.0) for _ in range(4)]
    assert [m.get_type() for m in got if m is not None] == ["HEARTBEAT", "HEARTBEAT"]
    assert link.counters.bad_signature_rejected == 1


def test_one_forged_signed_packet_does_not_blind_the_simulator_to_a_signed_client() -> None:
    """ArduPilot compares the hash before it keeps a stream's timestamp; so must the sim."""
    import time

    from pymavlink.dialects.v20 import ardupilotmega as mavlink

    from sitl.virtual import VirtualSitl
    from tests.reliability.security import KEY, WRONG_KEY

    vs = VirtualSitl("indoor", config={"signing": {"require": True, "key_hex": KEY.hex()}})
    end = vs.connect()
    link_id = end.link.index & 0xFF

    def encoder(key: bytes, ticks: int) -> mavlink.MAVLink:
        enc = mavlink.MAVLink(None, srcSystem=255, srcComponent=190)
        s = enc.signing
        s.secret_key, s.sign_outgoing, s.link_id, s.timestamp = key, True, link_id, ticks
        return enc

    now = int((time.time() - 1420070400) * 100_000)
    genuine = encoder(KEY, now)
    end.write(bytes(mavlink.MAVLink_heartbeat_message(6, 8, 0, 0, 4, 3).pack(genuine)))
    forged = mavlink.MAVLink_heartbeat_message(6, 8, 0, 0, 4, 3).pack(encoder(WRONG_KEY, now * 2))
    end.write(bytes(forged))
    guided = mavlink.MAVLink_command_long_message(1, 1, 176, 0, 1, 15, 0, 0, 0, 0, 0)
    end.write(bytes(guided.pack(genuine)))
    vs.run_for(0.1)
    assert vs.truth().mode == "GUIDED"  # the genuine command after the forgery was heard
    assert vs.sim.signing_rejected == 1
