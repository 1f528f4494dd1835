"""End-to-end tests of `graspeval evaluate` on the open hand placed against the wood block."""

from __future__ import annotations

import csv
import json

import numpy as np
import pytest
from typer.testing import CliRunner

from graspeval.assets.hands import load_hand_model
from graspeval.cli import app
from graspeval.io import write_hand_set
from graspeval.runner.jobs import SampleJob, WorkerSpec, run_job
from graspeval.runner.store import STORE_NAME, ResultStore

OBJECT = "036_wood_block"  # box: x, y in [-0.0425, 0.0425] m, z in [0, 0.2] m
FACE_X = 0.0425
# signed gap of the hand's lowest-x vertex to the block's +x face, metres (< 0: penetration)
GAPS = np.array([0.010, 0.002, -0.004, -0.008, 0.003])
KEYS = {"schema", "n_samples", "n_ok", "n_invalid", "n_sim_failed", "mpjpe_cm", "mpvpe_cm", "rr_mpjpe_cm",
        "rr_mpvpe_cm", "pa_mpjpe_cm", "pa_mpvpe_cm", "f5", "f15", "auc", "pd_mm", "siv_cm3",
        "siv_exact_cm3", "contact_ratio", "contact_iou", "sd_cm", "sd_std_cm", "sd_mujoco_cm", "sd_engine_agreement",
        "sd_crosscheck", "sd_provenance", "penetration_modes", "sd_jitter", "protocol", "invalid", "failed", "versions",
        "st_mpjpe_cm", "f5_unaligned", "f15_unaligned", "auc_unaligned", "auc_rr", "auc_st"}
ACCURACY = ("mpjpe_cm", "mpvpe_cm", "rr_mpjpe_cm", "rr_mpvpe_cm", "pa_mpjpe_cm", "pa_mpvpe_cm", "f5", "f15", "auc")
runner = CliRunner()


def _pose(angle: float, t) -> np.ndarray:
    c, s = np.cos(angle), np.sin(angle)
    pose = np.eye(4)
    pose[:3, :3] = [[c, -s, 0], [s, c, 0], [0, 0, 1]]
    pose[:3, 3] = t
    return pose


def _scene():
    """(hand_verts (N, V, 3) camera frame, poses (N, 4, 4)): hand palm-side at the block's +x face."""
    v = load_hand_model("openhand-right").v_template
    local = v - [v[:, 0].min(), v[:, 1].mean(), v[:, 2].mean()] + [0.0, 0.0, 0.1]
    verts, poses = [], []
    for i, gap in enumerate(GAPS):
        pose = _pose(0.3 * i, [0.01 * i, -0.02, 0.5])
        model = local + [FACE_X + gap, 0.0, 0.0]
        verts.append(model @ pose[:3, :3].T + pose[:3, 3])
        poses.append(pose)
    return np.array(verts, np.float32), np.array(poses, np.float32)


def _write(path, verts, poses, ids=None):
    ids = ids or [f"s{i}" for i in range(len(verts))]
    return write_hand_set(path, sample_id=ids, hand_verts=verts, hand_model="openhand-right",
                          object_id=[OBJECT] * len(verts), object_pose=poses)


@pytest.fixture(scope="module")
def files(tmp_path_factory):
    root = tmp_path_factory.mktemp("inputs")
    verts, poses = _scene()
    shifted = verts + np.float32([0.0, 0.01, 0.0])  # 1 cm along camera y
    return {"gt": _write(root / "gt.npz", verts, poses), "shifted": _write(root / "shifted.npz", shifted, poses),
            "verts": verts, "poses": poses, "root": root}


def _run(*args):
    result = runner.invoke(app, ["evaluate", *map(str, args), "--no-progress"])
    return result


def _load(out):
    return json.loads((out / "metrics.json").read_text())


def test_gt_as_prediction_is_perfect(files, tmp_path):
    r = _run(files["gt"], "--gt", files["gt"], "--out", tmp_path)
    assert r.exit_code == 0, r.output
    doc = _load(tmp_path)
    assert set(doc) == KEYS and doc["schema"] == "graspeval.metrics/1"
    assert doc["n_samples"] == 5 and doc["n_invalid"] == 0 and doc["failed"] == []
    for key in ("mpjpe_cm", "mpvpe_cm", "rr_mpjpe_cm", "rr_mpvpe_cm", "pa_mpjpe_cm", "pa_mpvpe_cm"):
        assert doc[key] == pytest.approx(0.0, abs=1e-6), key
    assert doc["f5"] == 1.0 and doc["f15"] == 1.0 and doc["auc"] == pytest.approx(1.0)
    assert doc["f5_unaligned"] == 1.0 and doc["f15_unaligned"] == 1.0 and doc["st_mpjpe_cm"] == pytest.approx(0.0, abs=1e-6)
    assert doc["auc_unaligned"] == doc["auc_rr"] == 1.0 and doc["auc_st"] == pytest.approx(1.0)
    assert doc["protocol"]["evaluation"] == "full" and doc["protocol"]["skipped"] == {}
    assert doc["contact_iou"] == 1.0
    # PD: the deepest vertex is the one placed against the face, so PD equals the known depth
    assert doc["pd_mm"] == pytest.approx(np.mean(np.maximum(-GAPS, 0)) * 1000, abs=1e-3)
    assert doc["contact_ratio"] == pytest.approx(0.8)  # every sample but the one 10 mm away
    assert doc["siv_cm3"] > 0
    # simulation is on by default: the obman protocol with the MuJoCo cross-check
    assert 0 <= doc["sd_cm"] <= 10.8 and doc["sd_mujoco_cm"] is not None and doc["n_sim_failed"] == 0
    assert doc["protocol"]["simulation"]["name"] == "obman" and doc["protocol"]["simulation_status"] == "on"
    assert doc["sd_crosscheck"]["pairs"]["protocol_vs_mujoco"]["n"] == 5
    assert doc["protocol"]["closed_hand"]["method"] == "topology faces_closed"
    # the engines' versions are part of what an SD number means
    import mujoco
    import pybullet  # noqa: F401

    assert doc["versions"]["mujoco"] == mujoco.__version__ and doc["versions"]["pybullet"] not in ("", "not installed")
    assert {"scipy", "coacd", "manifold3d", "machine"} <= set(doc["versions"])
    rows = list(csv.DictReader((tmp_path / "per_sample.csv").open()))
    assert [r["sample_id"] for r in rows] == ["s0", "s1", "s2", "s3", "s4"]
    assert [float(r["pd_mm"]) for r in rows] == pytest.approx(np.maximum(-GAPS, 0) * 1000, abs=1e-3)
    assert {r["status"] for r in rows} == {"ok"} and rows[0]["object_id"] == OBJECT


def test_engines_pybullet_skips_the_cross_check_only(files, tmp_path):
    both, alone = tmp_path / "both", tmp_path / "alone"
    assert _run(files["shifted"], "--gt", files["gt"], "--out", both).exit_code == 0
    r = _run(files["shifted"], "--gt", files["gt"], "--out", alone, "--engines", "pybullet")
    assert r.exit_code == 0, r.output
    a, b = (list(csv.DictReader((d / "per_sample.csv").open())) for d in (both, alone))
    assert [x["sd_cm"] for x in a] == [x["sd_cm"] for x in b] and all(x["sd_cm"] for x in b)
    assert all(x["sd_mujoco_cm"] for x in a) and not any(x["sd_mujoco_cm"] or x["sd_convex_hand_cm"] for x in b)
    assert _load(alone)["protocol"]["simulation"]["engines"] == ["pybullet"] and _load(alone)["sd_mujoco_cm"] is None
    assert "Not run: engines pybullet" in (alone / "report.md").read_text()
    bad = _run(files["shifted"], "--out", tmp_path / "bad", "--engines", "bullet")
    assert bad.exit_code == 2 and "--engines: expected a comma-separated subset" in bad.output
    assert not (tmp_path / "bad" / "metrics.json").exists()


def test_one_cm_translation(files, tmp_path):
    r = _run(files["shifted"], "--gt", files["gt"], "--out", tmp_path)
    assert r.exit_code == 0, r.output
    doc = _load(tmp_path)
    assert doc["mpjpe_cm"] == pytest.approx(1.0, abs=1e-4) and doc["mpvpe_cm"] == pytest.approx(1.0, abs=1e-4)
    for key in ("rr_mpjpe_cm", "rr_mpvpe_cm", "pa_mpjpe_cm", "pa_mpvpe_cm"):
        assert doc[key] == pytest.approx(0.0, abs=1e-4), key
    # float32 rounding leaves ~1e-9 m aligned errors, which miss only the curve's 0 mm threshold
    assert doc["f5"] == pytest.approx(1.0) and doc["auc"] == pytest.approx(1.0 - 0.5 / 99)


def test_plausibility_only_leaves_accuracy_null(files, tmp_path):
    r = _run(files["gt"], "--out", tmp_path, "--pd-mode", "cpf", "--no-sim")
    assert r.exit_code == 0, r.output
    doc = _load(tmp_path)
    assert all(doc[k] is None for k in ACCURACY + ("contact_iou",))
    assert doc["pd_mm"] is not None and doc["protocol"]["pd_mode"] == "cpf"
    assert doc["protocol"]["simulation_status"] == "disabled (--no-sim)"


def test_published_modes_carry_their_artefact(files, tmp_path):
    r = _run(files["gt"], "--out", tmp_path, "--no-sim", "--pd-mode", "grasptta", "--siv-mode", "legacy-surface")
    assert r.exit_code == 0, r.output
    doc = _load(tmp_path)
    pd, siv = doc["penetration_modes"]["pd"], doc["penetration_modes"]["siv"]
    assert pd["mode"] == "grasptta" and "batch_mesh_contains_points" in pd["reproduces"] and "1e-7" in pd["artefact"]
    m = pd["measured"]
    assert m["n_samples"] == 5 and 0.0 <= m["cutoff_skipped_share_mean"] <= m["cutoff_skipped_share_max"] <= 1.0
    rows = {r["sample_id"]: r for r in csv.DictReader((tmp_path / "per_sample.csv").open())}
    unconfirmed = [s for s, r in rows.items() if int(r["n_inside_unconfirmed"]) > 0]
    assert m["inside_unconfirmed"]["n"] == len(unconfirmed) and m["inside_unconfirmed"]["sample_ids"] == unconfirmed
    assert m["pd_mm"] == pytest.approx(doc["pd_mm"])
    assert m["pd_exact_test_mm"] == pytest.approx(np.mean([float(r["pd_exact_test_mm"]) for r in rows.values()]))
    assert siv["mode"] == "legacy-surface" and siv["measured"]["siv_cm3"] == pytest.approx(doc["siv_cm3"])
    # the two deepest samples penetrate 4 and 8 mm: the published test sees them on this block too
    assert [float(rows[f"s{i}"]["pd_mm"]) > 0 for i in range(5)] == [False, False, True, True, False]
    report = (tmp_path / "report.md").read_text()
    top = report[: report.index("## Headline")]
    assert "PD mode grasptta" in top and "the cutoff skips" in top and "SIV mode legacy-surface" in top
    plain = tmp_path / "plain"
    assert _run(files["gt"], "--out", plain, "--no-sim").exit_code == 0
    assert _load(plain)["penetration_modes"]["pd"]["measured"] is None
    plain_report = (plain / "report.md").read_text()
    assert "Published penetration modes" not in plain_report
    assert "pd_mode default: reproduces" in plain_report[plain_report.index("## Protocol"):]
    r = _run(files["gt"], "--out", tmp_path / "old", "--no-sim", "--pd-mode", "ray-parity")
    assert r.exit_code == 2 and "use 'grasptta'" in r.output and "Traceback" not in r.output


def test_siv_exact_is_offered_and_agrees_with_the_solid_estimate(files, tmp_path):
    r = _run(files["gt"], "--out", tmp_path, "--no-sim", "--siv-exact")
    assert r.exit_code == 0, r.output
    doc = _load(tmp_path)
    assert doc["siv_exact_cm3"] > 0.0 and doc["protocol"]["siv_exact"]
    # The 80^3 solid grid over the 20 cm block has 2.5 mm voxels along z: a few tenths of a cm^3.
    assert doc["siv_cm3"] == pytest.approx(doc["siv_exact_cm3"], abs=0.3)
    rows = list(csv.DictReader((tmp_path / "per_sample.csv").open()))
    assert [float(r["siv_exact_cm3"]) > 0 for r in rows] == [False, False, True, True, False]
    no_exact = tmp_path / "plain"
    assert _run(files["gt"], "--out", no_exact, "--no-sim").exit_code == 0
    assert _load(no_exact)["siv_exact_cm3"] is None


def test_bad_input_exits_2_and_writes_nothing(files, tmp_path):
    verts = files["verts"].copy()
    verts[2, 5, 0] = np.nan
    bad = files["root"] / "bad.npz"
    np.savez(bad, sample_id=np.array(["s0", "s1", "s2", "s3", "s4"]), hand_verts=verts,
             hand_model=np.array("openhand-right"), object_id=np.array([OBJECT] * 5), object_pose=files["poses"])
    out = tmp_path / "run"
    r = _run(bad, "--out", out)
    assert r.exit_code == 2 and "'s2'" in r.output and "NaN" in r.output and "Traceback" not in r.output
    assert not out.exists()
    r = _run(bad, "--out", out, "--skip-invalid")
    assert r.exit_code == 0, r.output
    doc = _load(out)
    assert doc["n_samples"] == 4 and doc["n_invalid"] == 1
    assert doc["invalid"][0]["sample_id"] == "s2" and "NaN" in doc["invalid"][0]["reasons"][0]


def test_unmatched_ground_truth_ids(files, tmp_path):
    partial = _write(files["root"] / "partial.npz", files["verts"][:3], files["poses"][:3], ["s0", "s1", "x9"])
    r = _run(partial, "--gt", files["gt"], "--out", tmp_path / "a")
    assert r.exit_code == 2 and "'x9'" in r.output and "'s3'" in r.output
    assert not (tmp_path / "a").exists()
    r = _run(partial, "--gt", files["gt"], "--out", tmp_path / "b", "--skip-invalid")
    doc = _load(tmp_path / "b")
    assert doc["n_samples"] == 2 and {i["sample_id"] for i in doc["invalid"]} == {"x9", "s2", "s3", "s4"}


def _numbers(doc):
    return {k: v for k, v in doc.items() if k != "versions"}


def test_resume_and_workers_give_the_same_numbers(files, tmp_path):
    one, two = tmp_path / "one", tmp_path / "two"
    assert _run(files["shifted"], "--gt", files["gt"], "--out", one).exit_code == 0
    first = _load(one)
    with _open(one) as store:
        store.delete(["s1", "s3"])
        assert store.done_ids() == {"s0", "s2", "s4"}
    assert _run(files["shifted"], "--gt", files["gt"], "--out", one).exit_code == 0
    assert _numbers(_load(one)) == _numbers(first)
    with _open(one) as store:
        assert [r.sample_id for r in store.all_results()] == ["s0", "s1", "s2", "s3", "s4"]
    r = _run(files["shifted"], "--gt", files["gt"], "--out", two, "--workers", "2")
    assert r.exit_code == 0, r.output
    assert _numbers(_load(two)) == _numbers(first)
    assert (two / "per_sample.csv").read_text() == (one / "per_sample.csv").read_text()
    r = _run(files["shifted"], "--gt", files["gt"], "--out", one, "--siv-mode", "legacy-surface")
    assert r.exit_code == 2 and "different protocol" in r.output


def _open(out):
    """The run's store, opened with the protocol and inputs it was made with."""
    import sqlite3

    conn = sqlite3.connect(out / STORE_NAME)
    protocol, inputs = conn.execute("SELECT protocol, inputs FROM runs").fetchone()
    conn.close()
    return ResultStore(out, json.loads(protocol), json.loads(inputs))


def test_failed_sample_is_recorded_not_raised(files):
    spec = WorkerSpec(hand_faces=np.zeros((0, 3), int), hand_faces_closed=np.zeros((0, 3), int))
    job = SampleJob(position=0, sample_id="s0", object_id="no_such_object",
                    hand_verts=files["verts"][0], object_pose=files["poses"][0])
    result = run_job(spec, job)
    assert result.status == "failed" and "no_such_object" in result.error


def _broken_simulator(hand_verts, hand_faces, model, pose):
    from graspeval.physics.config import LaunchedAwayError

    raise LaunchedAwayError("object flew off")


def _buggy_simulator(hand_verts, hand_faces, model, pose):
    return {"sd_cm": len(None)}  # a programming error, not a physics failure


def test_simulator_hook_failure_is_per_sample(files):
    from graspeval.assets.hands import load_topology

    topo = load_topology("openhand-right")
    spec = WorkerSpec(hand_faces=topo.faces, hand_faces_closed=topo.faces_closed, simulator=_broken_simulator)
    job = SampleJob(position=0, sample_id="s0", object_id=OBJECT, hand_verts=files["verts"][0],
                    object_pose=files["poses"][0])
    result = run_job(spec, job)
    assert result.status == "ok" and result.metrics["sim_error"] == "LaunchedAwayError: object flew off"
    assert result.metrics["sd_cm"] is None and result.metrics["contact_iou"] is None


def test_a_bug_in_the_simulation_is_an_internal_error_with_its_traceback_logged(files, tmp_path):
    from graspeval.assets.hands import load_topology
    from graspeval.runner.execute import ERRORS_LOG, run_jobs
    from graspeval.runner.jobs import ERR_INTERNAL
    from graspeval.runner.store import ResultStore

    topo = load_topology("openhand-right")
    spec = WorkerSpec(hand_faces=topo.faces, hand_faces_closed=topo.faces_closed, simulator=_buggy_simulator)
    job = SampleJob(position=0, sample_id="s0", object_id=OBJECT, hand_verts=files["verts"][0],
                    object_pose=files["poses"][0])
    result = run_job(spec, job)
    assert result.status == "failed" and result.error.startswith(ERR_INTERNAL + "TypeError")
    with ResultStore(tmp_path, {"p": 1}, {"i": 1}) as store:
        run_jobs([job], spec, store, progress=False)
        [stored] = store.all_results()
    assert stored.status == "failed" and stored.error.startswith(ERR_INTERNAL)
    log = (tmp_path / ERRORS_LOG).read_text()
    assert "--- sample s0: " + ERR_INTERNAL in log and "in _buggy_simulator" in log and "len(None)" in log


def test_custom_open_hand_is_capped(files, tmp_path):
    faces = load_hand_model("openhand-right").faces
    path = write_hand_set(files["root"] / "custom.npz", sample_id=["s0", "s1"], hand_verts=files["verts"][2:4],
                          hand_model="custom", hand_faces=faces, object_id=[OBJECT] * 2,
                          object_pose=files["poses"][2:4])
    r = _run(path, "--out", tmp_path)
    assert r.exit_code == 0, r.output
    doc = _load(tmp_path)
    closed = doc["protocol"]["closed_hand"]
    assert closed["method"].startswith("custom hand capped") and closed["cap_faces"] > 0
    assert doc["pd_mm"] == pytest.approx(6.0, abs=1e-3) and doc["siv_cm3"] > 0
