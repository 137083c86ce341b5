"""The tlog writer's stamps are int(clock * 1e6) (what it wrote before it truncated with
math.trunc), for the wall clock's values and awkward ones: near whole microseconds, ints,
zero, far future; NaN and infinities fail as int() fails."""

from __future__ import annotations

import math
import random
import struct

import pytest

from companion.tlog import _US_PER_S, TlogWriter


def _stamps(tmp_path, values: list[float]) -> list[int]:
    clock = iter(values)
    path = tmp_path / "s.tlog"
    with TlogWriter(path, clock=lambda: next(clock)) as tlog:
        for _ in values:
            tlog.write_packet(b"\xfd")
    data = path.read_bytes()
    return [struct.unpack_from(">Q", data, k * 9)[0] for k in range(len(values))]


def test_stamps_truncate_as_int_did(tmp_path):
    rng = random.Random(3)
    values = [0.0, 0, 1, 1766000000, 1766000000.0000005, 0.9999999, 1e-7, 2.5e-6, 1e12]
    values += [rng.uniform(1.7e9, 1.8e9) for _ in range(2000)]
    values += [math.nextafter(k / _US_PER_S, 0.0) for k in range(1, 200)]
    values += [math.nextafter(k / _US_PER_S, 1.0) for k in range(1, 200)]
    assert _stamps(tmp_path, values) == [int(v * _US_PER_S) for v in values]


@pytest.mark.parametrize(
    ("bad", "error"),
    [(math.nan, ValueError), (math.inf, OverflowError), (-math.inf, OverflowError)],
)
def test_non_finite_clocks_fail_as_int_failed(tmp_path, bad, error):
    with pytest.raises(error):
        int(bad * _US_PER_S)
    with pytest.raises(error):
        _stamps(tmp_path, [bad])
