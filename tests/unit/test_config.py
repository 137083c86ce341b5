"""Companion configuration: defaults, overlays, and errors that name file, field, expected, seen."""

from __future__ import annotations

import tomllib

import pytest

import tomlconf
from companion.config import DEFAULTS, ConfigError, load_config, to_table, with_overrides


def test_defaults_match_the_shared_vehicle_table():
    cfg = load_config()
    assert (cfg.identity.sysid, cfg.identity.compid) == (1, 191)
    assert cfg.head.servo == 9
    assert cfg.head.pwm_us == tuple(1000 + 125 * k for k in range(8))
    speeds = [round(cfg.motion.speed_m_s(level), 3) for level in range(5)]
    assert speeds == [0.178, 0.351, 0.440, 0.524, 0.613]  # docs/interfaces.md §3
    assert 2.0 <= cfg.steering.keepalive_hz <= 5.0
    assert cfg.sensors.light.name == "LIGHT"


def test_user_file_overlays_table_by_table(tmp_path):
    f = tmp_path / "rover.toml"
    f.write_text(
        '[head]\nservo = 10\n[steering]\nmethod = "position"\n[humaq.weights]\ngoal = 0.5\n'
    )
    cfg = load_config(f)
    assert cfg.head.servo == 10
    assert cfg.head.settle_s == 0.05  # untouched default
    assert cfg.steering.method == "position"
    assert cfg.humaq == {"weights": {"goal": 0.5}}
    assert cfg.source == str(f)


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ("[head]\nservoo = 3\n", "head.servoo: unknown key (known: servo, pwm_us, slew_deg_s,"),
        ("[head]\nservo = 'nine'\n", "head.servo: expected an integer, got 'nine'"),
        (
            "[steering]\nmethod = 'yaw_speed'\n",
            "steering.method: expected one of 'attitude', 'position', got 'yaw_speed'",
        ),
        (
            "[head]\npwm_us = [1000, 1200]\n",
            "head.pwm_us: expected a list of length >= 8, got [1000, 1200]",
        ),
        (
            "[steering]\nkeepalive_hz = 0.5\n",
            "steering.keepalive_hz: expected a number >= 2.0, got 0.5",
        ),
        (
            "[identity]\nsysid = 255\n",
            "identity: expected the vehicle's sysid with compid 191 (not 255",
        ),
        (
            "[sensors.battery]\ncritical_v = 8.0\n",
            "sensors.battery.critical_v: expected < low_v (7.4), got 8.0",
        ),
        (
            "[streams]\nNOT_A_MESSAGE = 1.0\n",
            "streams.NOT_A_MESSAGE: expected a MAVLink message name",
        ),
        ("[motion]\nstep_s = -1.0\n", "motion.step_s: expected a number > 0.0, got -1.0"),
        ("head = 3\n", "head: expected a table, got 3"),
        ("[motion]\nstep_s = nan\n", "motion.step_s: expected a finite number, got nan"),
        ("[streams]\nATTITUDE = 'x'\n", "streams.ATTITUDE: expected a number, got 'x'"),
        ("[run]\nretake_guided = 1\n", "run.retake_guided: expected true or false, got 1"),
    ],
)
def test_bad_values_name_file_field_expected_and_seen(tmp_path, text, message):
    f = tmp_path / "bad.toml"
    f.write_text(text)
    with pytest.raises(ConfigError) as err:
        load_config(f)
    assert str(f) in str(err.value)
    assert message in str(err.value)


def test_missing_and_malformed_files(tmp_path):
    with pytest.raises(ConfigError, match=r"nope\.toml: file not found"):
        load_config(tmp_path / "nope.toml")
    f = tmp_path / "broken.toml"
    f.write_text("[head\n")
    with pytest.raises(ConfigError, match="not valid TOML"):
        load_config(f)


def test_overrides_and_round_trip_through_toml():
    cfg = with_overrides(load_config(), {"goal": {"light_threshold": 700.0}})
    assert cfg.goal.light_threshold == 700.0
    table = to_table(cfg)
    assert tomllib.loads(tomlconf.dumps(table)) == table
    assert load_config(overrides=table) == cfg
    assert tomlconf.packaged(*DEFAULTS)["goal"]["light_threshold"] != 700.0
