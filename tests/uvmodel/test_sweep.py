"""`uvmodel sweep`: grid parsing, a two-setting sweep on tiny models (refine, graspeval evaluate with the
simulation, graspeval compare), a planted worse setting failing the gate (exit 1), resume, refused folders."""

from __future__ import annotations

import csv
import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from tiny_maps import write_tiny_maps
from uvmodel.infer.refine import RefineConfig
from uvmodel.infer.sweep import Setting, SweepError, parse_grid, parse_setting, run_sweep, settings_of

DEMO = Path("assets/demo")
REPO = Path(__file__).resolve().parents[2]
BASE = RefineConfig(max_steps=4, region="all")


def test_grid_parsing_casts_by_option_type_and_names_mistakes():
    grid = parse_grid(["lr=1e-6, 1e-2", "max_steps=10,100", "optimizer=adam,sgd"])
    assert grid == [("lr", [1e-6, 1e-2]), ("max_steps", [10, 100]), ("optimizer", ["adam", "sgd"])]
    assert isinstance(grid[1][1][0], int)
    settings = settings_of(grid)
    assert len(settings) == 8 and settings[1].label == "lr=1e-06 max_steps=10 optimizer=sgd"
    assert settings[0].slug == "lr1e-06_max_steps10_optimizeradam"
    assert settings[0].config(RefineConfig()).lr == 1e-6 and settings[7].config(RefineConfig()).max_steps == 100
    for bad, match in ((["speed=1"], "unknown option 'speed'"), (["lr=fast"], "'fast' is not a float"),
                       (["lr"], "expected NAME=V1,V2"), (["lr=1,1"], "repeated"), (["lr=1", "lr=2"], "twice"),
                       (["max_steps=1.5"], "not a int"), (["lr=nan"], "not finite"), ([], "at least one axis")):
        with pytest.raises(SweepError, match=match):
            parse_grid(bad)
    assert parse_setting("max_steps=10, lr=1e-2", grid[:2]) == Setting((("lr", 1e-2), ("max_steps", 10)))
    with pytest.raises(SweepError, match=r"missing \['max_steps'\]"):
        parse_setting("lr=1e-2", grid[:2])
    with pytest.raises(SweepError, match=r"not in the grid \['w_kl'\]"):
        parse_setting("lr=1e-2,max_steps=10,w_kl=2", grid[:2])


@pytest.fixture(scope="module")
def tiny_inputs(tmp_path_factory):
    """A tiny GraspVAE and the maps of a tiny RGB2UV on 4 demo samples."""
    import numpy as np

    from uvmodel.train.commands import run_train_vae

    root = tmp_path_factory.mktemp("sweep_inputs")
    run_train_vae("graspvae", DEMO, None, None, None, root / "vae", "tiny", progress=False, log=lambda m: None)
    write_tiny_maps(root, 4)

    with np.load(DEMO / "gt.npz", allow_pickle=False) as gt:  # the ground truth of the 4 predicted samples
        np.savez(root / "gt.npz", **{k: gt[k] if gt[k].ndim == 0 else gt[k][:4] for k in gt.files})
    return root / "vae" / "best.pt", root / "maps.npz", root / "gt.npz"


def _mtimes(out: Path) -> dict[str, int]:
    return {p.parent.name: p.stat().st_mtime_ns for p in (out / "settings").glob("*/refine.json")}


QUIET = dict(base=BASE, progress=False, log=lambda m: None, n_boot=200, sd_replicates=1)  # 2 SD runs per sample


@pytest.fixture(scope="module")
def planted_sweep(tiny_inputs, tmp_path_factory):
    """The two-setting sweep with a planted worse setting, and an untouched copy of its folder (the --select test
    adds only the z_0 decode to it instead of redoing both settings)."""
    import shutil

    vae, maps, GT = tiny_inputs
    root = tmp_path_factory.mktemp("planted")
    # lr 30: Adam moves every latent coordinate by about 30 per step, pushing the tiny decoder's hand into the
    # object (a planted, much worse setting: PD rises from about 2 to about 11 mm)
    result = run_sweep(vae, maps, DEMO, GT, root / "sweep", parse_grid(["lr=1e-6,30"]), gates=["pd_mm:+50%"], **QUIET)
    shutil.copytree(root / "sweep", root / "copy")
    return root / "sweep", result, root / "copy"


def test_two_setting_sweep_gates_a_planted_worse_setting_and_resumes(tiny_inputs, planted_sweep):
    vae, maps, GT = tiny_inputs
    out, result, _ = planted_sweep
    quiet = QUIET
    assert result["baseline"] == "lr=1e-06" and result["invalid"] == {}
    [gate] = result["gates"]
    assert gate["run"] == "lr=30" and gate["failed"] and gate["value"] > 1.5 * gate["baseline"]
    paired = result["paired"]["lr=30"]["pd_mm"]
    assert paired["low"] > 0  # the interval excludes 0
    for slug in ("lr1e-06", "lr30"):
        metrics = json.loads((out / "settings" / slug / "eval" / "metrics.json").read_text())
        assert metrics["n_samples"] == 4 and metrics["sd_cm"] is not None  # the simulation ran
        record = json.loads((out / "settings" / slug / "refine.json").read_text())
        assert record["settings"]["max_steps"] == 4 and record["settings"]["region"] == "all"
    summary = (out / "summary.md").read_text()
    assert "| lr=1e-06 |" in summary and "| lr=30 |" in summary and "FAIL pd_mm:+50%: run lr=30" in summary
    table = [line for line in summary.splitlines() if line.startswith("| lr=")]
    assert table[0].endswith("| baseline | baseline | baseline |") and "baseline" not in table[1]
    rows = (out / "summary.csv").read_text().splitlines()
    assert len(rows) == 3 and rows[0].startswith("setting,lr,refine_s,steps_mean")
    # the SD difference's interval holds both runs' simulation noise (as the gates'), the others are compare's
    with (out / "summary.csv").open() as fh:
        worse = [r for r in csv.DictReader(fh) if r["setting"] == "lr=30"][0]
    sd, noise = result["paired"]["lr=30"]["sd_cm"], np.hypot(*result["sd_noise"].values())
    assert noise > 0 and float(worse["d_sd_cm_low"]) == pytest.approx(sd["mean"] - np.hypot(sd["mean"] - sd["low"], noise))
    assert float(worse["d_pd_mm_low"]) == pytest.approx(paired["low"])
    assert (out / "compare" / "compare.html").is_file() and (out / "trajectories.png").stat().st_size > 5000
    # the same command again redoes nothing; a grown grid runs only its new setting. lr 1e4 explodes: the
    # setting is reported invalid (graspeval refuses its hands) and fails every gate, the sweep goes on
    before = _mtimes(out)
    run_sweep(vae, maps, DEMO, GT, out, parse_grid(["lr=1e-6,30"]), **quiet)
    assert _mtimes(out) == before
    grown = run_sweep(vae, maps, DEMO, GT, out, parse_grid(["lr=1e-6,30,1e-3,1e4"]), gates=["pd_mm:+50%"], **quiet)
    after = _mtimes(out)
    assert set(after) == {"lr1e-06", "lr30", "lr0.001"} and all(after[k] == before[k] for k in before)
    assert [r["name"] for r in grown["runs"]] == ["lr=1e-06", "lr=30", "lr=0.001"]
    assert list(grown["invalid"]) == ["lr=10000"] and "beyond 10 m" in grown["invalid"]["lr=10000"]
    assert {g["run"]: g["failed"] for g in grown["gates"]} == {"lr=30": True, "lr=0.001": False, "lr=10000": True}
    assert "| lr=10000 | invalid output" in (out / "summary.md").read_text()
    # a folder of other inputs is refused before any work
    with pytest.raises(SweepError, match="holds a sweep of other inputs \\(gt_sha256 differ\\)"):
        run_sweep(vae, maps, DEMO, DEMO / "pred_small.npz", out, parse_grid(["lr=1e-6"]), **quiet)

    # the CLI on the finished folder: the gate fails -> exit 1; a tolerant gate passes -> exit 0
    env = {**os.environ, "PYTHONPATH": str(REPO)}
    cmd = [sys.executable, "-m", "uvmodel", "sweep", "--vae", str(vae), "--maps", str(maps), "--data", str(DEMO),
           "--gt", str(GT), "--out", str(out), "--grid", "lr=1e-6,30", "--region", "all", "--max-steps", "4",
           "--n-boot", "200", "--sd-replicates", "1"]
    res = subprocess.run(cmd + ["--fail-on", "pd_mm:+50%"], capture_output=True, text=True, env=env, cwd=REPO)
    assert res.returncode == 1, res.stderr[-2000:]
    assert "FAIL pd_mm:+50%: run lr=30" in res.stderr and "Traceback" not in res.stderr
    res = subprocess.run(cmd + ["--fail-on", "pd_mm:+100000%"], capture_output=True, text=True, env=env, cwd=REPO)
    assert res.returncode == 0, res.stderr[-2000:]
    assert _mtimes(out) == after


def test_cli_user_mistakes_exit_2_without_traceback(tiny_inputs, tmp_path):
    vae, maps, GT = tiny_inputs
    env = {**os.environ, "PYTHONPATH": str(REPO)}
    base = [sys.executable, "-m", "uvmodel", "sweep", "--vae", str(vae), "--maps", str(maps), "--data", str(DEMO),
            "--gt", str(GT), "--out", str(tmp_path / "s")]
    for extra, message in ((["--grid", "speed=1,2"], "unknown option 'speed'"),
                           (["--grid", "lr=1e-6,1e-3", "--baseline", "max_steps=3"], "not in the grid"),
                           (["--grid", "lr=1e-6", "--fail-on", "mpjpe_cm:+x"], "mpjpe_cm:+x")):
        res = subprocess.run(base + extra, capture_output=True, text=True, env=env, cwd=REPO)
        assert res.returncode == 2 and message in res.stderr and "Traceback" not in res.stderr, res.stderr[-1500:]
    assert not (tmp_path / "s" / "settings").exists()  # nothing was refined


def test_select_judges_every_setting_against_the_z0_decode_with_sd_and_writes_a_record(tiny_inputs, planted_sweep,
                                                                                     tmp_path):
    """--select: the z_0 decode is added, each setting gets paired MPJPE and SD intervals against it (SD with both
    runs' simulation noise), the planted worse setting is not chosen, and the record names the sweep's split, so
    `uvmodel benchmark` refuses to score that split with it."""
    from uvmodel.infer import benchmark
    from uvmodel.infer.selection import RULE_NAME, read_selection

    vae, maps, GT = tiny_inputs
    out = planted_sweep[2]  # the planted sweep's two settings, done: only the z_0 decode is new
    lines = []
    result = run_sweep(vae, maps, DEMO, GT, out, parse_grid(["lr=1e-6,30"]), base=BASE, progress=False,
                       log=lines.append, n_boot=200, sd_replicates=1, select=True)
    assert sorted(p.parent.name for p in (out / "settings").glob("*/refine.json")) == ["lr1e-06", "lr30",
                                                                                      "max_steps0"]
    assert any("the z_0 decode (max_steps=0)" in line and "added" in line for line in lines)
    sel = result["selection"]
    by = {c["label"]: c for c in sel["candidates"]}
    assert set(by) == {"lr=1e-06", "lr=30", "max_steps=0"} and by["max_steps=0"]["d_mpjpe_cm"] is None
    assert sel["rule"] == RULE_NAME and sel["criterion"] == ["pd_mm", "mpjpe_cm", "sd_cm"]
    for label in ("lr=1e-06", "lr=30"):
        assert by[label]["d_sd_cm"]["sim_noise"] > 0 and by[label]["d_mpjpe_cm"]["low"] <= by[label]["d_mpjpe_cm"]["high"]
    chosen = min((c for c in sel["candidates"] if c["admissible"]), key=lambda c: (c["pd_mm"], c["mpjpe_cm"]))
    assert sel["label"] == chosen["label"] != "lr=30" and sum(c["chosen"] for c in sel["candidates"]) == 1
    assert by["lr=30"]["pd_mm"] > by["max_steps=0"]["pd_mm"]
    # the value is `uvmodel benchmark --refine`'s text of the whole chosen setting (the sweep's base included)
    assert benchmark.parse_options(sel["value"], RefineConfig, "--refine") == RefineConfig(**sel["config"])
    assert RefineConfig(**sel["config"]).region == "all"
    record = read_selection([out / "selection.json"])["refine"]
    assert record["chosen_on"]["n_samples"] == 4 and Path(record["chosen_on"]["data"]).resolve() == DEMO.resolve()
    assert "Selection (lowest-pd-no-worse-than-z0" in (out / "summary.md").read_text()
    # chosen on (part of) the demo split: a benchmark of the demo split with this record is refused
    with pytest.raises(benchmark.BenchmarkError, match="the same folder"):
        benchmark.run_benchmark(DEMO, Path("assets/models"), tmp_path / "bench",
                                benchmark.BenchmarkConfig(selection=(str(out / "selection.json"),)))


def test_refine_options_are_recorded_and_sweepable(tiny_inputs, tmp_path):
    """The attraction term and the stop rule are refine settings like any other: refine.json records them (from the
    API and from `uvmodel refine`'s flags), trajectories.csv has the attraction column, a grid sweeps them."""
    from uvmodel.infer.refine import run_refine

    vae, maps, _ = tiny_inputs
    config = RefineConfig(max_steps=3, region="all", w_attract=0.5, attract_reach_m=0.03, stop="clear", touch_m=0.001)
    run_refine(vae, maps, DEMO, tmp_path / "api" / "refined.npz", config)
    settings = json.loads((tmp_path / "api" / "refine.json").read_text())["settings"]
    assert {k: settings[k] for k in ("w_attract", "attract_reach_m", "stop", "touch_m")} == {
        "w_attract": 0.5, "attract_reach_m": 0.03, "stop": "clear", "touch_m": 0.001}
    with (tmp_path / "api" / "trajectories.csv").open() as fh:
        rows = list(csv.DictReader(fh))
    assert list(rows[0]) == ["sample_id", "step", "total", "kl", "pene_m", "deepest_m", "attract_m"]
    env = {**os.environ, "PYTHONPATH": str(REPO)}
    res = subprocess.run([sys.executable, "-m", "uvmodel", "refine", "--vae", str(vae), "--maps", str(maps), "--data",
                          str(DEMO), "--out", str(tmp_path / "cli" / "refined.npz"), "--max-steps", "2", "--region",
                          "all", "--w-attract", "2", "--stop", "clear"], capture_output=True, text=True, env=env,
                         cwd=REPO)
    assert res.returncode == 0, res.stderr[-2000:]
    settings = json.loads((tmp_path / "cli" / "refine.json").read_text())["settings"]
    assert settings["w_attract"] == 2.0 and settings["stop"] == "clear" and settings["attract_reach_m"] == 0.02
    res = subprocess.run([sys.executable, "-m", "uvmodel", "refine", "--vae", str(vae), "--maps", str(maps), "--data",
                          str(DEMO), "--out", str(tmp_path / "bad" / "refined.npz"), "--stop", "never"],
                         capture_output=True, text=True, env=env, cwd=REPO)
    assert res.returncode == 2 and "stop: expected one of tol, clear" in res.stderr and "Traceback" not in res.stderr
    grid = parse_grid(["w_attract=0,1", "stop=tol,clear"])
    assert [s.label for s in settings_of(grid)][-1] == "w_attract=1 stop=clear"
    assert settings_of(grid)[-1].config(BASE) == RefineConfig(max_steps=4, region="all", w_attract=1.0, stop="clear")
