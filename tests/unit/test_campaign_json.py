"""`humaq campaign --json`'s object (summary_json) for two methods: the documented shape."""

from __future__ import annotations

import json
import math

import pytest

from mission.campaign import default_settings
from mission.report import summary_json
from tests.unit.test_report_paired import LIMIT, _campaign


def test_summary_json_shape_for_two_methods() -> None:
    results = [r for r in _campaign(trials=3, sets=2) if r.method in ("humaq", "fresh")]
    out = summary_json(results, default_settings(), [("indoor", "humaq"), ("indoor", "fresh")])
    assert set(out) == {"confidence", "reference", "report", "missions", "paired"}
    methods = out["missions"]["indoor"]["methods"]
    assert list(methods) == ["humaq", "fresh"]
    h = methods["humaq"]
    assert h["set_names"] == ["A", "B"] and h["sets"] == 2 and h["trials"] == 3
    assert len(h["updates_mean"]) == 2 and h["update_limit"] == LIMIT
    assert h["last_over_first"]["value"] == pytest.approx(
        h["updates_mean"][1] / h["updates_mean"][0]
    )
    assert [(p["method"], p["set"]) for p in out["paired"]] == [("fresh", "A"), ("fresh", "B")]
    assert out["paired"][0]["wilcoxon_p"] is None and out["paired"][0]["note"]
    json.dumps(out, allow_nan=False)  # valid JSON: no NaN anywhere
    assert not math.isnan(out["paired"][1]["diff_mean"])
