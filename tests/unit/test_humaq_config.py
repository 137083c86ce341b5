"""The [humaq] configuration: TOML defaults, overrides, and errors that say what was wrong."""

import pytest

from companion.humaq.config import HumaqConfigError, default_config_dict, load_humaq_config


def test_defaults_come_from_the_toml_file():
    cfg = load_humaq_config()
    raw = default_config_dict()
    assert cfg.learning.gamma == raw["learning"]["gamma"]
    assert cfg.weights.goal == 0.6 and cfg.weights.obstacle == 0.3 and cfg.weights.hunger == 0.1
    assert cfg.speed.levels_rpm == (34.0, 67.0, 84.0, 100.0, 117.0)
    assert cfg.zones.edges_cm == (50.0, 100.0, 150.0, 200.0)
    assert cfg.speed.rpm(2) == 84.0


def test_overrides_replace_single_values_and_keep_the_rest():
    cfg = load_humaq_config({"learning": {"gamma": 0.9}, "arbiter": {"name": "w_learning"}})
    assert cfg.learning.gamma == 0.9
    assert cfg.arbiter.name == "w_learning"
    assert cfg.learning.beta_initial == load_humaq_config().learning.beta_initial


def test_effective_config_round_trips_through_a_plain_dict():
    cfg = load_humaq_config({"rewards": {"repetition_scale": 10}})
    assert load_humaq_config(cfg.to_dict()) == cfg


@pytest.mark.parametrize(
    ("overrides", "message"),
    [
        ({"learnin": {}}, "humaq.learnin: unknown key \\(known: preset, learning, "),
        ({"learning": {"gama": 0.5}}, "humaq.learning.gama: unknown key \\(known: gamma, "),
        ({"learning": {"gamma": 1.5}}, r"humaq.learning.gamma: expected a number <= 1.0, got 1.5"),
        ({"learning": {"gamma": "high"}}, "humaq.learning.gamma: expected a number, got 'high'"),
        ({"learning": {"gamma": True}}, "expected a number, got True"),
        ({"repetition": {"window": 2.5}}, "humaq.repetition.window: expected an integer, got 2.5"),
        ({"exploration": {"strategy": "ucb"}}, "expected one of .*'softmax'.*got 'ucb'"),
        (
            {"zones": {"edges_cm": [50, 40, 150, 200]}},
            r"zones.edges_cm: expected strictly increasing values, got \[50.0, 40.0",
        ),
        (
            {"speed": {"levels_rpm": [34, 67]}},
            r"levels_rpm: expected a list of length >= 5, got \[34, 67\]",
        ),
        (
            {"weights": {"goal": 0.5}},
            r"weights: expected goal \+ obstacle \+ hunger = 1 .* got \(0.5, 0.3, 0.1\)",
        ),
        (
            {"learning": {"init_low": 2.0}},
            r"learning.init_low: expected < init_high \(1.0\), got 2.0",
        ),
        ({"learning": 3}, "humaq.learning: expected a table, got 3"),
        ({"hunger": {"allow_shutdown_when_fine": 1}}, "expected true or false, got 1"),
        (
            {"exploration": {"temperature_initial": 0}},
            "temperature_initial: expected a number > 0.0, got 0",
        ),
    ],
)
def test_bad_values_are_errors_naming_field_expected_and_seen(overrides, message):
    with pytest.raises(HumaqConfigError, match=message):
        load_humaq_config(overrides)


def test_overrides_must_be_a_table():
    with pytest.raises(HumaqConfigError, match="expected a table of overrides, got list"):
        load_humaq_config([1, 2])  # type: ignore[arg-type]
