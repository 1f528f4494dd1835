"""Gates that know the noise: `compare --fail-on` fails on a real regression, never on float-level reruns."""

from __future__ import annotations

import json

import numpy as np
import pytest
from sd_samples import placements
from typer.testing import CliRunner

from graspeval.cli import app
from graspeval.io.schema import write_hand_set
from graspeval.report.compare import GateError, evaluate_gates, gate_line, parse_gate

runner = CliRunner()
N = 8


def _write(path, verts, poses, ids, objs):
    return write_hand_set(path, sample_id=ids, hand_verts=verts.astype(np.float32), hand_model="openhand-right",
                          object_id=objs, object_pose=poses.astype(np.float32))


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    """The same grasps as given, rerun with 1e-6 m of vertex noise (twice), and with every hand 2 cm off its object."""
    root = tmp_path_factory.mktemp("gates")
    ids, verts, poses, objs = placements(N, seed=4)
    rng = np.random.default_rng(1)
    files = {"base": _write(root / "base.npz", verts, poses, ids, objs)}
    for k in (1, 2):
        noisy = verts.astype(np.float64) + rng.normal(0.0, 1e-6, size=verts.shape)
        files[f"rerun{k}"] = _write(root / f"rerun{k}.npz", noisy, poses, ids, objs)
    files["off"] = _write(root / "off.npz", verts.astype(np.float64) + [0.0, 0.02, 0.0], poses, ids, objs)  # +y: below
    out = {}
    for name, path in files.items():
        result = runner.invoke(app, ["sd", str(path), "--out", str(root / name), "--engines", "pybullet",
                                     "--sd-replicates", "1", "--workers", "1", "--no-progress"])
        assert result.exit_code == 0, result.output
        out[name] = root / name
    return out


def _compare(runs, other, tmp_path, *extra):
    return runner.invoke(app, ["compare", str(runs["base"]), str(runs[other]), "--out", str(tmp_path / other),
                               "--fail-on", "sd_cm:+5%", *extra])


@pytest.mark.parametrize("other", ["rerun1", "rerun2"])
def test_a_float_level_rerun_never_fails_the_gate(runs, other, tmp_path):
    # even a limit of 0.001 cm, far below the rerun's change of the mean, holds: the interval contains 0
    result = _compare(runs, other, tmp_path, "--fail-on", "sd_cm:+0.001")
    assert result.exit_code == 0, result.output
    checks = json.loads((tmp_path / other / "compare.json").read_text())["gates"]
    for check in checks:
        assert check["judged_on"] == "interval" and check["sim_noise"] > 0 and not check["failed"]
        assert check["interval"][0] <= 0.0 <= check["interval"][1]
    assert "95 % interval" in result.output and "simulation noise" in result.output


def test_hands_moved_off_their_objects_always_fail(runs, tmp_path):
    for rule in ("interval", "mean"):
        result = _compare(runs, "off", tmp_path / rule, "--gate", rule)
        assert result.exit_code == 1, result.output
        assert "FAIL sd_cm:+5%" in result.output
    [check] = json.loads((tmp_path / "interval" / "off" / "compare.json").read_text())["gates"]
    assert check["interval"][0] > check["limit"] and check["worsening"] > 1.0  # cm
    assert "95 % interval of worse by" in (tmp_path / "interval" / "off" / "compare.md").read_text()


def _result(mean, low, high, base=1.0, noise=(None, None), metric="sd_cm"):
    diff = {"baseline": base, "value": base + mean, "diff": mean}
    return {"baseline": "a", "differences": {"b": {metric: diff}},
            "paired": {"b": {metric: {"mean": mean, "low": low, "high": high}}},
            "sd_noise": {"a": noise[0], "b": noise[1]}}


def test_interval_rule_against_the_mean_rule():
    gate = parse_gate("sd_cm:+0.1")
    # mean worse by 0.29 (over the limit 0.1) but the interval holds values within the limit: noise, not a finding
    [check] = evaluate_gates(_result(0.29, -0.07, 0.70), [gate])
    assert check["judged_on"] == "interval" and not check["failed"]
    assert evaluate_gates(_result(0.29, -0.07, 0.70), [gate], "mean")[0]["failed"]
    assert evaluate_gates(_result(0.29, 0.15, 0.40), [gate])[0]["failed"]  # the whole interval beyond the limit
    with pytest.raises(GateError, match="--gate"):
        evaluate_gates(_result(0.29, 0.15, 0.40), [gate], "median")


def test_simulation_noise_widens_the_sd_interval_in_quadrature():
    gate = parse_gate("sd_cm:+0.1")
    # sampling interval [0.15, 0.40] alone fails; with both runs' noise of 0.06 and 0.08 (hypot 0.1) the near end is
    # 0.29 - hypot(0.14, 0.1) = 0.118 > 0.1: still fails; with noise 0.2 each it passes
    [tight] = evaluate_gates(_result(0.29, 0.15, 0.40, noise=(0.06, 0.08)), [gate])
    assert tight["sim_noise"] == pytest.approx(0.1) and tight["interval"][0] == pytest.approx(0.29 - np.hypot(0.14, 0.1))
    assert tight["failed"]
    [wide] = evaluate_gates(_result(0.29, 0.15, 0.40, noise=(0.2, 0.2)), [gate])
    assert not wide["failed"] and "simulation noise" in gate_line(wide)
    [unknown] = evaluate_gates(_result(0.29, 0.15, 0.40, noise=(None, 0.2)), [gate])
    assert unknown["sim_noise_unknown"] == ["baseline a"] and "no replicates" in gate_line(unknown)


def test_scores_fail_when_the_interval_lies_below_the_baseline_by_more_than_the_limit():
    gate = parse_gate("f5:+0.02")  # higher is better: worse = lower
    assert evaluate_gates(_result(-0.05, -0.08, -0.03, base=0.6, metric="f5"), [gate])[0]["failed"]
    check = evaluate_gates(_result(-0.05, -0.08, -0.01, base=0.6, metric="f5"), [gate])[0]
    assert not check["failed"] and check["interval"] == pytest.approx([0.01, 0.08])


def test_with_sim_noise_and_the_runs_noise():
    from types import SimpleNamespace

    from graspeval.report.compare import sim_noise_of, with_sim_noise

    wide = with_sim_noise({"mean": 1.0, "low": 0.7, "high": 1.4, "n": 9}, 0.4)
    assert wide["low"] == pytest.approx(0.5) and wide["high"] == pytest.approx(1.0 + np.hypot(0.4, 0.4))
    assert wide["n"] == 9 and with_sim_noise({"mean": 1.0, "low": 0.7, "high": 1.4}, 0.0)["low"] == 0.7
    runs = [SimpleNamespace(metrics={"sd_noise_cm": 0.3}), SimpleNamespace(metrics={"sd_noise_cm": 0.4})]
    assert sim_noise_of(runs) == pytest.approx(0.5)
    assert sim_noise_of(runs + [SimpleNamespace(metrics={"sd_noise_cm": None})]) is None
