"""metrics.json keys and per_sample.csv columns of the grasp metrics, from hand-made per-sample rows."""

import numpy as np
import pytest

from graspeval.physics.stability import DIRECTION_KEYS
from graspeval.report.grasp_summary import Q1_COLUMNS, grasp_summary
from graspeval.report.plots import grouped_bars_png


def _row(disp, disp_mujoco, **extra):
    row = {}
    for suffix, d in (("", disp), ("_mujoco", disp_mujoco)):
        held = [x < 2.0 for x in d]
        row |= {f"stable6{suffix}": int(all(held)), f"stable6_count{suffix}": sum(held),
                **{f"disp6{suffix}_{k}_cm": x for k, x in zip(DIRECTION_KEYS, d)}}
    return row | extra


def test_stability_rates_and_agreement():
    rows = [_row([0.1] * 6, [0.2] * 6), _row([5.0] + [0.1] * 5, [0.2] * 6),
            _row([5.0] * 6, [5.0] * 6, stable6_error="pybullet +x: LaunchedAwayError: ...")]
    doc, columns = grasp_summary(rows, {"stability": {"threshold_cm": 2.0, "engines": ["pybullet", "mujoco"]}})
    assert doc["stable6_rate"] == pytest.approx(1 / 3) and doc["stable6_rate_mujoco"] == pytest.approx(2 / 3)
    assert doc["stable6_count"] == pytest.approx((6 + 5 + 0) / 3)
    assert doc["stable6_rate_px"] == pytest.approx(1 / 3) and doc["stable6_rate_nx"] == pytest.approx(2 / 3)
    agree = doc["stable6_agreement"]["protocol_vs_mujoco"]
    assert agree["n"] == 3 and agree["stable6"] == pytest.approx(2 / 3) and agree["px"] == pytest.approx(2 / 3)
    assert doc["stable6_engine_agreement"] == agree["stable6"] and doc["n_stable6_failed"] == 1
    assert "stable6_rate_convex_hand" not in doc  # rows without the convex-hand run
    assert columns[0] == "stable6" and columns[-1] == "stable6_error"


def test_q1_keys_skip_missing_graspit():
    rows = [{"q1": 0.0, "q1_graspit": None}, {"q1": 0.2, "q1_graspit": 0.5}, {"q1": 0.0, "q1_graspit": 0.7}]
    doc, columns = grasp_summary(rows, {"q1": {"friction_mu": 0.5}})
    assert doc["q1"] == pytest.approx(0.2 / 3) and doc["q1_force_closure"] == pytest.approx(1 / 3)
    assert doc["q1_graspit"] == pytest.approx(0.6) and doc["q1_graspit_n"] == 2
    assert columns == Q1_COLUMNS


def test_nothing_asked_nothing_written():
    assert grasp_summary([{"q1": 1.0}], {"pd_mode": "default"}) == ({}, ())


def test_grouped_bars():
    png = grouped_bars_png(["a", "b"], [[0.5, None], [1.0, 0.25]], ["one", "two"], "y", "x", "t")
    assert png[:8] == b"\x89PNG\r\n\x1a\n"
    with pytest.raises(ValueError, match="series"):
        grouped_bars_png(["a", "b"], [[0.5]], ["one"], "y", "x", "t")
