"""The shared configuration layer: one merge rule, and errors that name the layer, the key
path, what was expected and what was seen."""

from __future__ import annotations

from typing import Annotated, Literal

import pytest
from msgspec import Meta

import tomlconf
from tomlconf import ConfigError, Section


class Inner(Section):
    level: Annotated[int, Meta(ge=0, le=4)]
    mode: Literal["fast", "slow"]
    edges: tuple[float, ...]

    def __post_init__(self) -> None:
        tomlconf.increasing("edges", self.edges)


class Outer(Section):
    inner: Inner
    rates: dict[str, float]
    free: dict[str, object]


DEFAULTS = {"inner": {"level": 1, "mode": "fast", "edges": [1.0, 2.0]}, "rates": {"A": 1.0},
            "free": {"deep": {"x": 1, "y": 2}}}  # fmt: skip


def _build(user: dict) -> Outer:
    return tomlconf.build(Outer, [("defaults", DEFAULTS), ("user.toml", user)])


def test_tables_merge_key_by_key_everything_else_replaces():
    cfg = _build({"inner": {"edges": [5.0]}, "free": {"deep": {"y": 3}}, "rates": {"B": 2}})
    assert cfg.inner == Inner(level=1, mode="fast", edges=(5.0,))
    assert cfg.free == {"deep": {"x": 1, "y": 3}}
    assert cfg.rates == {"A": 1.0, "B": 2.0}
    assert DEFAULTS["free"] == {"deep": {"x": 1, "y": 2}}  # the layers are not changed


@pytest.mark.parametrize(
    ("user", "message"),
    [
        ({"inner": {"levl": 2}}, "user.toml: inner.levl: unknown key (known: level, mode, edges)"),
        ({"inner": {"level": 9}}, "user.toml: inner.level: expected an integer <= 4, got 9"),
        ({"inner": {"level": True}}, "user.toml: inner.level: expected an integer, got True"),
        ({"inner": {"mode": "warp"}}, "inner.mode: expected one of 'fast', 'slow', got 'warp'"),
        ({"inner": {"edges": [2.0, 1.0]}}, "inner.edges: expected strictly increasing values"),
        ({"inner": 3}, "user.toml: inner: expected a table, got 3"),
        ({"rates": {"B": "x"}}, "user.toml: rates.B: expected a number, got 'x'"),
        ({"rates": {"B": float("nan")}}, "rates.B: expected a finite number, got nan"),
    ],
)
def test_errors_name_layer_path_expected_and_seen(user, message):
    with pytest.raises(ConfigError) as err:
        _build(user)
    assert message in str(err.value)


def test_a_missing_key_says_what_belongs_there():
    with pytest.raises(ConfigError, match=r"^inner\.mode: missing \(expected one of 'fast'"):
        tomlconf.build(Outer, [("", {**DEFAULTS, "inner": {"level": 1, "edges": []}})])


def test_a_schema_read_off_the_defaults_keeps_their_keys_and_types():
    schema = tomlconf.schema_of(DEFAULTS, open_tables=("free",))
    assert tomlconf.to_table(tomlconf.build(schema, [("d", DEFAULTS)])) == DEFAULTS
    with pytest.raises(ConfigError, match=r"inner\.level: expected an integer, got 1\.5"):
        tomlconf.build(schema, [("d", DEFAULTS), ("u", {"inner": {"level": 1.5}})])
    assert tomlconf.build(schema, [("d", DEFAULTS), ("u", {"free": {"new": 1}})]).free["new"] == 1
