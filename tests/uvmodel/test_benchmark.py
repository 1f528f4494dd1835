"""`uvmodel benchmark`: option parsing, the checkpoints' folder, and the whole table on a handful of demo samples
with tiny models trained from scratch (`--train --preset tiny`: RGB2UV, its maps, GraspVAE, Hand Only and the
MANO CNN baseline), the simulation included; resume, refused folders and the CLI's user mistakes."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from uvmodel.infer.benchmark import BenchmarkConfig, BenchmarkError, find_models, parse_options, run_benchmark
from uvmodel.infer.benchmark_stats import ROWS, pattern_checks
from uvmodel.infer.benchmark_table import TABLE_NOTES, read_notes
from uvmodel.infer.fit import FitConfig
from uvmodel.infer.refine import RefineConfig

DEMO = Path("assets/demo")
REPO = Path(__file__).resolve().parents[2]


def test_options_parse_by_field_type_and_name_mistakes():
    c = parse_options("lr=1e-2, max_steps=100,region=proximity", RefineConfig, "--refine")
    assert (c.lr, c.max_steps, c.region) == (1e-2, 100, "proximity") and isinstance(c.max_steps, int)
    assert parse_options("", FitConfig, "--fit") == FitConfig()
    for text, match in (("speed=1", "unknown option 'speed'"), ("lr", "NAME=VALUE"), ("lr=fast", "not a float"),
                        ("max_steps=1.5", "not a int"), ("lr=inf", "not finite"), ("region=nowhere", "region")):
        with pytest.raises(BenchmarkError, match=match):
            parse_options(text, RefineConfig, "--refine")
    with pytest.raises(BenchmarkError, match="unknown option 'limits'"):  # not a plain number or string
        parse_options("limits=1", FitConfig, "--fit")


def test_a_setting_off_the_papers_objective_gets_the_papers_objective_as_its_own_row():
    """The paper's-objective row keeps the optimiser (lr, tol, max_steps, optimizer) and resets the objective."""
    from uvmodel.infer.benchmark_settings import TABLE_REFINE, paper_refine

    assert paper_refine(TABLE_REFINE) == "lr=0.01,max_steps=100"
    assert paper_refine("") is None and paper_refine("lr=1e-2,max_steps=7,optimizer=sgd") is None  # already it
    assert paper_refine("w_attract=1,stop=clear") == ""  # the paper's own setting: RefineConfig's defaults
    assert paper_refine("max_steps=0,region=proximity") is None  # no step: both decode z_0


def test_models_folder_needs_one_checkpoint_per_model(tmp_path):
    found = find_models(Path("assets/models"), "cpu")
    assert sorted(found) == ["graspvae", "handonly", "manocnn", "rgb2uv"]
    assert found["rgb2uv"].name == "rgb2uv_cpu.pt"
    (tmp_path / "rgb2uv.pt").write_bytes(b"x")
    (tmp_path / "manocnn").mkdir()
    (tmp_path / "manocnn" / "best.pt").write_bytes(b"x")
    with pytest.raises(BenchmarkError, match=r"has no graspvae_tiny\.pt, handonly_tiny\.pt"):
        find_models(tmp_path, "tiny")


def test_pattern_checks_follow_the_paired_intervals():
    """A claim holds exactly when its interval lies on the claimed side of 0; n.s. and the wrong side do not."""
    def ci(low, high):
        return {"mean": (low + high) / 2, "low": low, "high": high, "rel": -0.1}
    keys = ("mpjpe_cm", "mpvpe_cm", "pd_mm", "siv_cm3", "sd_cm")
    pairs = {p: {k: ci(-2.0, -1.0) for k in keys} for p in
             ("rgb2uv-handonly", "rgb2uv-handobject", "manocnn-rgb2uv", "manofit-rgb2uv", "manocnn-handonly",
              "manofit-handonly")}
    pairs["rgb2uv-handonly"]["mpjpe_cm"] = ci(-0.5, 0.5)   # n.s.: does not hold
    pairs["rgb2uv-handobject"]["mpjpe_cm"] = ci(0.1, 0.3)  # higher: the claimed trade
    pairs["manofit-rgb2uv"]["pd_mm"] = ci(1.0, 2.0)        # the wrong side
    doc = {"paired": pairs, "rows": [{"row": "rgb2uv", "cells": {"contact_iou": {"value": 0.7}}}]}
    checks = {(c["pair"], c["metric"]): c for c in pattern_checks(doc)}
    assert checks[("rgb2uv-handonly", "mpjpe_cm")]["holds"] is False
    assert checks[("rgb2uv-handonly", "mpjpe_cm")]["reason"]
    assert checks[("rgb2uv-handonly", "mpvpe_cm")]["holds"] is True
    assert checks[("rgb2uv-handobject", "mpjpe_cm")]["holds"] is True      # costs accuracy, as claimed
    assert checks[("rgb2uv-handobject", "mpvpe_cm")]["holds"] is False     # lower: not the claimed trade
    assert checks[("rgb2uv-handobject", "pd_mm")]["holds"] is True
    assert checks[("manofit-rgb2uv", "pd_mm")]["observed"] == "higher" and not checks[("manofit-rgb2uv", "pd_mm")]["holds"]
    assert checks[("rgb2uv", "contact_iou")]["holds"] is True
    assert checks[("manocnn-rgb2uv", "sd_cm")]["paper"] == "-20 %"  # 3.28 vs 4.08 in PAPER.md


def test_pose_claims_are_checked_on_both_alignments_and_counted_once_per_alignment():
    """A claim about MPJPE / MPVPE is checked on the absolute and on the Procrustes-aligned variant (the paper does
    not say which it used), each beside the paper's one change; each alignment counts the paper's 28 claims once."""
    from uvmodel.infer.benchmark_stats import CHECK_KEYS, count_checks

    def ci(low, high):
        return {"mean": (low + high) / 2, "low": low, "high": high, "rel": -0.1}
    pairs = {p: {k: ci(-2.0, -1.0) for k in CHECK_KEYS} for p in
             ("rgb2uv-handonly", "rgb2uv-handobject", "manocnn-rgb2uv", "manofit-rgb2uv", "manocnn-handonly",
              "manofit-handonly")}
    pairs["rgb2uv-handonly"]["mpjpe_cm"] = ci(0.1, 0.2)       # absolute: Hand Only worse
    pairs["rgb2uv-handonly"]["pa_mpjpe_cm"] = ci(-0.2, -0.1)  # aligned: Hand Only better
    pairs["manofit-rgb2uv"]["pa_mpvpe_cm"] = ci(-0.1, 0.1)    # n.s. on the aligned only, with MANO Fit
    checks = pattern_checks({"paired": pairs, "rows": [{"row": "rgb2uv", "cells": {"contact_iou": {"value": 0.7}}}]})
    by = {(c["pair"], c["metric"]): c for c in checks}
    assert len(checks) == 40 and by[("rgb2uv-handonly", "pa_mpjpe_cm")]["alignment"] == "procrustes"
    assert not by[("rgb2uv-handonly", "mpjpe_cm")]["holds"] and by[("rgb2uv-handonly", "pa_mpjpe_cm")]["holds"]
    assert by[("rgb2uv-handonly", "pa_mpjpe_cm")]["paper"] == by[("rgb2uv-handonly", "mpjpe_cm")]["paper"] == "-9 %"
    assert by[("manofit-rgb2uv", "pa_mpvpe_cm")]["reason"] == "manofit_pose"
    assert by[("rgb2uv-handobject", "pd_mm")]["alignment"] is None
    counts = count_checks(checks)
    # absolute: all but the handonly MPJPE and the trade claims (lower where "higher" is claimed: 2 of them)
    assert counts["absolute"] == {"held": 25, "judged": 28, "held_without_manofit": 15, "judged_without_manofit": 18}
    assert counts["procrustes"] == {"held": 25, "judged": 28, "held_without_manofit": 16,
                                    "judged_without_manofit": 18}


def test_an_sd_verdict_within_its_simulation_noise_of_the_edge_is_not_robust():
    """A replicated SD check whose deciding end lies within sqrt(2) x the pair's simulation noise of 0 is marked:
    another machine may give the other verdict; beyond it, and for metrics without simulation noise, it is robust."""
    from uvmodel.infer.benchmark_table import _edge, _edge_count

    def ci(low, high, noise=None):
        out = {"mean": (low + high) / 2, "low": low, "high": high, "rel": -0.1}
        return out if noise is None else {**out, "sim_noise": noise}
    keys = ("mpjpe_cm", "mpvpe_cm", "pd_mm", "siv_cm3", "sd_cm")
    pairs = {p: {k: ci(-2.0, -1.0) for k in keys} for p in
             ("rgb2uv-handonly", "rgb2uv-handobject", "manocnn-rgb2uv", "manofit-rgb2uv", "manocnn-handonly",
              "manofit-handonly")}
    pairs["manocnn-rgb2uv"]["sd_cm"] = ci(-0.6, 0.02, noise=0.25)    # n.s., 0.02 from the edge: may flip
    pairs["manocnn-handonly"]["sd_cm"] = ci(-0.66, -0.08, noise=0.25)  # holds, 0.08 < 0.35: may flip
    pairs["manofit-rgb2uv"]["sd_cm"] = ci(-0.9, -0.4, noise=0.25)    # holds, 0.40 > 0.35: stands
    pairs["manofit-handonly"]["sd_cm"] = ci(-0.6, -0.01)             # no simulation noise recorded: robust
    pairs["rgb2uv-handonly"]["mpjpe_cm"] = ci(-0.5, -0.001)          # not SD: robust however near
    checks = {(c["pair"], c["metric"]): c for c in pattern_checks({"paired": pairs, "rows": []})}
    assert checks[("manocnn-rgb2uv", "sd_cm")]["robust"] is False and not checks[("manocnn-rgb2uv", "sd_cm")]["holds"]
    assert checks[("manocnn-handonly", "sd_cm")]["robust"] is False and checks[("manocnn-handonly", "sd_cm")]["holds"]
    assert checks[("manofit-rgb2uv", "sd_cm")]["robust"] is True
    assert checks[("manofit-handonly", "sd_cm")]["robust"] is True
    assert checks[("rgb2uv-handonly", "mpjpe_cm")]["robust"] is True
    assert _edge(checks[("manocnn-rgb2uv", "sd_cm")]) == " †" and _edge(checks[("manofit-rgb2uv", "sd_cm")]) == ""
    judged = list(checks.values())
    assert "2 verdicts (1 holding, 1 not) lie within the simulation noise" in _edge_count(judged)


def test_every_note_a_check_can_name_is_in_the_notes_file(tmp_path):
    """The checks name their note; the words live beside the checkpoints (assets/models/table_notes.md)."""
    def ci(low, high):
        return {"mean": (low + high) / 2, "low": low, "high": high, "rel": None}
    pairs = {p: {k: ci(-0.5, 0.5) for k in ("mpjpe_cm", "mpvpe_cm", "pd_mm", "siv_cm3", "sd_cm")} for p in
             ("rgb2uv-handonly", "rgb2uv-handobject", "manocnn-rgb2uv", "manofit-rgb2uv", "manocnn-handonly",
              "manofit-handonly")}
    checks = pattern_checks({"paired": pairs, "rows": []})  # nothing holds: every check names its note
    notes = read_notes(TABLE_NOTES)
    assert {c["reason"] for c in checks} <= set(notes) and all(notes.values())
    (tmp_path / "notes.md").write_text("# title\n\nwhat the file is\n\n## one (where)\n\nfirst\nline\n\n## two\nsecond\n")
    assert read_notes(tmp_path / "notes.md") == {"one": "first line", "two": "second"}


def test_one_job_runs_the_steps_here_in_order_and_the_first_failure_stops(tmp_path, monkeypatch):
    """--jobs 1: no pool (an evaluation may start its own); done steps are kept, a step a dependency of which never
    runs is refused, a step's ValueError comes back as a BenchmarkError naming it."""
    from uvmodel.infer import benchmark

    ran = []

    def fake(folder: str) -> None:
        if folder.endswith("bad"):
            raise ValueError("no good")
        ran.append(Path(folder).name)
        Path(folder).mkdir()

    monkeypatch.setitem(benchmark.STEPS, "fake", fake)
    step = lambda name, *deps: benchmark.Step(name, "fake", {"folder": str(tmp_path / name)}, deps, tmp_path / name)  # noqa: E731
    seconds = benchmark._schedule([step("a"), step("b", "a")], 1, log=print)
    assert ran == ["a", "b"] and set(seconds) == {"a", "b"}
    lines = []
    assert benchmark._schedule([step("a"), step("b", "a")], 1, log=lines.append) == {}
    assert lines == ["a: done before, kept", "b: done before, kept"]
    with pytest.raises(BenchmarkError, match="steps wait for steps that never run: z"):
        benchmark._schedule([step("c", "z")], 1, log=print)
    with pytest.raises(BenchmarkError, match="^bad: no good$"):
        benchmark._schedule([step("bad"), step("d", "bad")], 1, log=print)
    assert ran == ["a", "b"]


@pytest.fixture(scope="module")
def tiny_run(tmp_path_factory, isolated_cache):
    """The whole benchmark, models trained from scratch with the tiny preset on 8 demo samples, scored on 4."""
    from uvmodel.infer.benchmark import subset_split

    root = tmp_path_factory.mktemp("bench")
    train, _ = subset_split(DEMO, DEMO / "gt.npz", root / "train_split", 8)
    config = BenchmarkConfig(n=4, train=True, preset="tiny", epochs=1, train_data=str(train), n_boot=200,
                             sd_replicates=1,
                             fit="adam_steps=20,lbfgs_steps=5", refine="lr=1e-2,max_steps=3,region=proximity,w_kl=1e-4")
    extra = {"noisy": DEMO / "pred_large.npz"}
    lines = []
    doc = run_benchmark(DEMO, None, root / "out", config, extra=extra, log=lines.append)
    return root / "out", config, extra, doc


def test_tiny_benchmark_writes_every_row_from_graspeval(tiny_run):
    out, config, extra, doc = tiny_run
    names = [r["row"] for r in doc["rows"]]
    assert names == [r.key for r in ROWS] + ["handobject_paper", "noisy"]
    for name in names:  # each row is graspeval's own run: the table's value is its metrics.json value
        metrics = json.loads((out / "evals" / name / "metrics.json").read_text())
        row = next(r for r in doc["rows"] if r["row"] == name)
        assert metrics["n_samples"] == 4 and row["n_samples"] == 4
        assert metrics["sd_jitter"]["k"] == 1 and metrics["sd_noise_cm"] is not None  # replicated SD
        for key in ("mpjpe_cm", "pa_mpjpe_cm", "mpvpe_cm", "pa_mpvpe_cm", "pd_mm", "sd_cm", "sd_mujoco_cm"):
            assert row["cells"][key]["value"] == metrics[key]
        ci = row["cells"]["pd_mm"]["ci"]
        assert ci["low"] <= metrics["pd_mm"] <= ci["high"]
        assert (out / "evals" / name / "report.html").is_file()
    gt = next(r for r in doc["rows"] if r["row"] == "gt")
    assert gt["cells"]["mpjpe_cm"]["value"] == 0 and gt["cells"]["contact_iou"]["value"] == 1
    assert gt["paper_dexycb"]["pd_mm"] == 4.58
    # the trained models are the tiny preset's, and MANO CNN's hands come from its own network
    for kind in ("rgb2uv", "manocnn", "graspvae", "handonly"):
        assert (out / "train" / kind / "best.pt").is_file()
    pred = json.loads((out / "rows" / "manocnn" / "pred.json").read_text())
    assert pred["checkpoint"].endswith("train/manocnn/best.pt")
    # the paired differences are graspeval compare's: same bootstrap, same samples
    compare = json.loads((out / "compare" / "compare.json").read_text())
    assert compare["baseline"] == "rgb2uv"
    assert compare["paired"]["handobject"]["pd_mm"]["mean"] == pytest.approx(doc["paired"]["rgb2uv-handobject"]["pd_mm"]["mean"])
    md = (out / "table.md").read_text()
    assert "paper, DexYCB" in md and "another dataset" in md and "Does the paper's pattern hold here?" in md
    # the SD columns come from the published protocol (SD_PROTOCOL, obman-exact) and say so
    assert doc["sd_provenance"]["protocol"] == "obman-exact" and doc["sd_provenance"]["comparable_to_published"]
    assert "SD comes from protocol obman-exact" in md and "is comparable to published SD" in md
    for name in names:
        assert json.loads((out / "evals" / name / "metrics.json").read_text())["protocol"]["simulation"]["name"] == \
            "obman-exact"
    assert str(out) not in md and str(Path.cwd()) not in md  # no machine paths in a committed table
    # both alignments in the columns and the checks, each alignment's count stated
    assert "| PA-MPJPE (cm) |" in md and "| PA-MPVPE (cm) |" in md
    assert {c["metric"] for c in doc["checks"]} >= {"pa_mpjpe_cm", "pa_mpvpe_cm"}
    assert doc["check_counts"]["absolute"]["judged"] == doc["check_counts"]["procrustes"]["judged"] == 28
    assert "Counting each claim once: with absolute MPJPE and MPVPE" in md
    # no selection record: the table says which split chose nothing, and that the models saw the test samples
    sel = doc["selection"]
    assert sel["test_split"]["n_samples"] == 105 and "sample_hashes" not in sel["test_split"]
    assert sel["settings"]["refine"] == {"value": config.refine, "chosen_on": None,
                                         "source": "--refine on the command line"}
    assert sel["settings"]["checkpoints"]["train_data_overlap"].startswith("both are (subsets of)")
    assert "never used for training or for choosing a setting" not in md
    assert "No setting of this table comes with a selection record" in md
    assert "Its training split and the test split overlap: both are (subsets of)" in md
    assert (out / "table.png").stat().st_size > 10_000
    csv_rows = (out / "table.csv").read_text().splitlines()
    assert csv_rows[0].startswith("row,source,mpjpe_cm") and len(csv_rows) == 1 + 8 + 6
    # the setting is not the paper's objective: its row refines with the same optimiser on L_KL + L_pene (contact)
    assert doc["refine_paper"] == "lr=0.01,max_steps=3"
    paper = json.loads((out / "rows" / "handobject_paper" / "refine.json").read_text())["settings"]
    assert (paper["lr"], paper["max_steps"], paper["region"], paper["w_kl"], paper["w_attract"]) == (0.01, 3, "contact", 1.0, 0.0)
    assert "Hand+Object's setting is not the paper's objective" in md and "| Hand+Object, paper's objective |" in md


def test_rerun_keeps_every_step_and_other_settings_are_refused(tiny_run):
    out, config, extra, doc = tiny_run
    stamp = {p: p.stat().st_mtime_ns for p in (out / "rows").glob("*/pred.npz")}
    lines = []
    again = run_benchmark(DEMO, None, out, config, extra=extra, log=lines.append)
    assert all("done before, kept" in line for line in lines) and len(lines) == 6 + 5 + 8
    assert {p: p.stat().st_mtime_ns for p in (out / "rows").glob("*/pred.npz")} == stamp
    strip = lambda d: {k: v for k, v in d.items() if k != "seconds"}  # noqa: E731
    assert json.dumps(strip(again), sort_keys=True) == json.dumps(strip(doc), sort_keys=True)
    other = BenchmarkConfig(**{**config.__dict__, "refine": "lr=1e-3,max_steps=3,region=proximity,w_kl=1e-4"})
    with pytest.raises(BenchmarkError, match="other inputs or settings"):
        run_benchmark(DEMO, None, out, other, extra=extra)


def test_interrupted_step_is_redone(tiny_run, tmp_path):
    """A step's output appears whole or not at all: a left-over .tmp folder is replaced, and a missing row redone."""
    import shutil

    out, config, extra, doc = tiny_run
    work = tmp_path / "copy"
    shutil.copytree(out, work)
    shutil.rmtree(work / "rows" / "handonly")
    shutil.rmtree(work / "evals" / "handonly")
    (work / "rows" / "handonly.tmp").mkdir()
    (work / "rows" / "handonly.tmp" / "pred.npz").write_bytes(b"half")
    lines = []
    again = run_benchmark(DEMO, None, work, config, extra=extra, log=lines.append)
    assert not (work / "rows" / "handonly.tmp").exists()
    redone = next(r for r in again["rows"] if r["row"] == "handonly")
    before = next(r for r in doc["rows"] if r["row"] == "handonly")
    assert redone["cells"]["mpjpe_cm"]["value"] == before["cells"]["mpjpe_cm"]["value"]  # deterministic
    assert sum("done before" in line for line in lines) == 19 - 2


def test_cli_user_mistakes_exit_2_without_traceback(tmp_path):
    from typer.testing import CliRunner

    from uvmodel.cli import app

    runner = CliRunner()
    base = ["--out", str(tmp_path / "o")]
    cases = [
        (["--data", str(tmp_path), "--models", "assets/models"], "not a test split"),
        (["--data", "assets/demo", "--models", str(tmp_path)], "has no rgb2uv_cpu.pt"),
        (["--data", "assets/demo", "--models", "assets/models", "--extra", "noisy"], "expected NAME=FILE"),
        (["--data", "assets/demo", "--models", "assets/models", "--extra", "gt=assets/demo/gt.npz"], "must be new"),
        (["--data", "assets/demo", "--models", "assets/models", "--extra", "x=nothere.npz"], "not a file"),
        (["--data", "assets/demo", "--models", "assets/models", "--refine", "speed=3"], "unknown option 'speed'"),
        (["--data", "assets/demo", "--train"], "--train-data must be"),
        (["--data", "assets/demo", "--models", "assets/models", "--epochs", "2"], "only with --train"),
        (["--data", "assets/demo"], "--models: expected"),
    ]
    for args, message in cases:
        r = runner.invoke(app, ["benchmark", *args, *base])
        assert r.exit_code == 2, (args, r.output)
        assert message in r.output and "Traceback" not in r.output, (args, r.output)
        assert r.exception is None or isinstance(r.exception, SystemExit), (args, r.exception)
    assert not (tmp_path / "o" / "rows").exists()  # nothing ran
    # the installed entry point: one mistake, exit 2, one line, no traceback
    env = {**os.environ, "PYTHONPATH": str(REPO)}
    r = subprocess.run([sys.executable, "-m", "uvmodel", "benchmark", "--data", "assets/demo", "--models",
                        str(tmp_path), *base], capture_output=True, text=True, env=env, cwd=REPO, timeout=120)
    assert r.returncode == 2 and "has no rgb2uv_cpu.pt" in r.stderr and "Traceback" not in r.stderr


def test_sd_protocol_default_is_the_published_one_and_bad_names_exit_2(tmp_path):
    from graspeval.physics.simulator import PROTOCOLS
    from uvmodel.infer.records import SD_PROTOCOL, SD_PROTOCOLS

    assert SD_PROTOCOLS == PROTOCOLS and SD_PROTOCOL == "obman-exact"
    assert BenchmarkConfig().sd_protocol == SD_PROTOCOL
    for command in (["benchmark", "--data", str(DEMO), "--out", str(tmp_path / "b")],
                    ["sweep", "--vae", "x.pt", "--maps", "m.npz", "--data", str(DEMO), "--gt", str(DEMO / "gt.npz"),
                     "--out", str(tmp_path / "s"), "--grid", "lr=1e-3"]):
        res = subprocess.run([sys.executable, "-m", "uvmodel", *command, "--sd-protocol", "coacd"],
                             capture_output=True, text=True)
        assert res.returncode == 2 and "--sd-protocol: expected one of obman, obman-vhacd, obman-exact" in res.stderr
        assert "Traceback" not in res.stderr
