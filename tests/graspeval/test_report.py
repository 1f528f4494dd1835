"""The run report: report.md + self-contained report.html written by `evaluate`, rebuilt by `graspeval report`."""

from __future__ import annotations

import base64
import io
import json
import re
import shutil

import numpy as np
import pytest
from PIL import Image
from typer.testing import CliRunner

from graspeval.assets.hands import load_hand_model
from graspeval.cli import app
from graspeval.evaluate import EvaluateConfig, evaluate
from graspeval.io import write_hand_set
from graspeval.physics.config import LaunchedAwayError
from graspeval.report.markdown import Figure, Heading, Table, render_markdown
from graspeval.report.pictures import worst_samples
from graspeval.report.rundir import load_run

OBJECT = "036_wood_block"  # proxy box: x, y in [-0.0425, 0.0425] m, z in [0, 0.2] m
FACE_X = 0.0425
GAPS = np.array([0.006, 0.001, -0.003, -0.009])  # hand's lowest-x vertex to the +x face, metres (< 0: inside)
runner = CliRunner()


class FakeSimulator:
    """Deterministic stand-in for the SD hook: SD grows with the sample's x offset; one sample fails."""

    protocol = {"simulator": "fake-for-tests"}

    def __call__(self, hand_verts, hand_faces, model, pose):
        local = (hand_verts - pose[:3, 3]) @ pose[:3, :3]
        gap_mm = (local[:, 0].min() - FACE_X) * 1000
        if gap_mm > 5:
            raise LaunchedAwayError("object flew off")  # a hook reports a simulation failure by a typed error
        return {"sd_cm": float(abs(gap_mm) + 1.0)}


def _scene():
    v = load_hand_model("openhand-right").v_template
    local = v - [v[:, 0].min(), v[:, 1].mean(), v[:, 2].mean()] + [0.0, 0.0, 0.1]
    verts, poses = [], []
    for i, gap in enumerate(GAPS):
        c, s = np.cos(0.4 * i), np.sin(0.4 * i)
        pose = np.eye(4)
        pose[:3, :3] = [[c, -s, 0], [s, c, 0], [0, 0, 1]]
        pose[:3, 3] = [0.01 * i, -0.02, 0.5]
        verts.append((local + [FACE_X + gap, 0.0, 0.0]) @ pose[:3, :3].T + pose[:3, 3])
        poses.append(pose)
    return np.array(verts, np.float32), np.array(poses, np.float32)


def _write(path, verts, poses):
    return write_hand_set(path, sample_id=[f"s{i}" for i in range(len(verts))], hand_verts=verts,
                          hand_model="openhand-right", object_id=[OBJECT] * len(verts), object_pose=poses)


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    root = tmp_path_factory.mktemp("report")
    verts, poses = _scene()
    gt = _write(root / "gt.npz", verts, poses)
    # shifted 8 mm along the block's long axis: accuracy errors, the same PD
    pred = _write(root / "pred.npz", verts + np.float32([0.0, 0.0, 0.008]), poses)
    evaluate(pred, root / "acc", gt, EvaluateConfig(progress=False, simulate=False))
    evaluate(pred, root / "sim", None, EvaluateConfig(progress=False), simulator=FakeSimulator())
    return {"root": root, "acc": root / "acc", "sim": root / "sim", "pred": pred, "gt": gt}


def _images(html: str) -> list[bytes]:
    return [base64.b64decode(m) for m in re.findall(r'src="data:image/png;base64,([A-Za-z0-9+/=]+)"', html)]


def test_evaluate_writes_a_self_contained_report(runs):
    out = runs["acc"]
    html = (out / "report.html").read_text()
    assert "<script" not in html and "http://" not in html and "https://" not in html
    assert re.findall(r'src="([^"]{0,20})', html) and all(s.startswith("data:image/png;base64,")
                                                          for s in re.findall(r'src="([^"]{0,22})', html))
    images = _images(html)
    # PD and SIV histograms, the accuracy scatter, 4 worst samples; no SD histogram (not simulated)
    assert len(images) == 7
    for png in images:
        with Image.open(io.BytesIO(png)) as im:
            assert im.size[0] > 100 and np.asarray(im.convert("L")).std() > 5
    doc = json.loads((out / "metrics.json").read_text())
    headline = html[html.index('id="headline"'):html.index("</table>", html.index('id="headline"'))]
    assert f"{doc['mpjpe_cm']:.2f}" in headline and f"{doc['pd_mm']:.2f}" in headline
    assert "not simulated" in headline and "PD" in headline and "SIV" in headline
    assert 'id="per-object"' in html and ">proxy<" in html
    md = (out / "report.md").read_text()
    linked = re.findall(r"\]\((report_files/[^)]+\.png)\)", md)
    assert len(linked) == 7 and all((out / p).is_file() for p in linked)
    assert "| MPJPE |" in md and "not simulated" in md


def test_worst_samples_by_pd_without_simulation(runs):
    run = load_run(runs["acc"])
    picked = worst_samples(run, 8)
    pd = [s.value for s in picked]
    assert [s.by for s in picked] == ["pd_mm"] * 4 and pd == sorted(pd, reverse=True)
    assert picked[0].sample_id == "s3" and picked[0].value == pytest.approx(9.0, abs=1e-3)
    assert "s3 (036_wood_block)" in picked[0].caption() and "SD not simulated" in picked[0].caption()


def test_simulated_run_ranks_by_sd_and_lists_failures(runs):
    run = load_run(runs["sim"])
    picked = worst_samples(run, 8)
    assert [s.by for s in picked] == ["sd_cm"] * 3  # s0 failed its simulation
    assert [s.sample_id for s in picked] == ["s3", "s2", "s1"]
    html = (runs["sim"] / "report.html").read_text()
    assert "±" in html and "no ground truth" in html
    assert len(_images(html)) == 3 + 3  # PD, SIV, SD histograms; 3 pictures
    problems = html[html.index('id="problems"'):]
    assert "s0" in problems and "simulation failed" in problems and "object flew off" in problems


def test_report_command_rebuilds_from_the_folder_alone(runs, tmp_path):
    out = tmp_path / "copy"
    shutil.copytree(runs["acc"], out)
    before = (out / "report.html").read_text().replace("report: acc", "report: copy")
    (out / "report.html").unlink()
    shutil.rmtree(out / "report_files")
    r = runner.invoke(app, ["report", str(out)])
    assert r.exit_code == 0, r.output
    assert (out / "report.html").read_text() == before and (out / "report_files" / "worst_1.png").is_file()


def test_report_without_the_predictions_still_has_every_number(runs, tmp_path):
    out = tmp_path / "moved"
    shutil.copytree(runs["acc"], out)
    sources = json.loads((out / "sources.json").read_text())
    sources["pred"]["path"] = str(tmp_path / "gone.npz")
    (out / "sources.json").write_text(json.dumps(sources))
    r = runner.invoke(app, ["report", str(out)])
    assert r.exit_code == 0, r.output
    html = (out / "report.html").read_text()
    assert "pictures unavailable" in html and "gone.npz" in html and 'id="headline"' in html
    assert not (out / "report_files" / "worst_1.png").exists()  # stale pictures removed


def test_report_of_a_folder_that_is_not_a_run(tmp_path):
    r = runner.invoke(app, ["report", str(tmp_path)])
    assert r.exit_code == 2 and "not a graspeval run folder" in r.output and "Traceback" not in r.output


def test_invalid_samples_are_listed_with_reasons(runs, tmp_path):
    verts, poses = _scene()
    verts[1, 7, 2] = np.nan
    bad = tmp_path / "bad.npz"
    np.savez(bad, sample_id=np.array(["s0", "s1", "s2", "s3"]), hand_verts=verts,
             hand_model=np.array("openhand-right"), object_id=np.array([OBJECT] * 4), object_pose=poses)
    evaluate(bad, tmp_path / "run", None, EvaluateConfig(progress=False, skip_invalid=True, simulate=False))
    html = (tmp_path / "run" / "report.html").read_text()
    problems = html[html.index('id="problems"'):]
    assert "s1" in problems and "invalid input" in problems and "NaN" in problems


def test_markdown_blocks():
    png = b"\x89PNG fake"
    md = render_markdown([Heading("T", 1), Table(("a", "b"), (("x|y", "1"),)), Figure(png, "f", "alt", "cap")], "img")
    assert md == "# T\n\n| a | b |\n|---|---|\n| x\\|y | 1 |\n\n![alt](img/f.png)\n*cap*\n"


def test_a_picture_that_cannot_be_drawn_is_a_note(runs, tmp_path, monkeypatch):
    import graspeval.report.pictures as pictures

    out = tmp_path / "run"
    shutil.copytree(runs["sim"], out)
    draw = pictures._draw

    def failing(hs, faces, library, geoms, i, object_id, size):
        if str(hs.sample_id[i]) == "s2":
            raise ValueError("cannot frame this hand")
        return draw(hs, faces, library, geoms, i, object_id, size)

    monkeypatch.setattr(pictures, "_draw", failing)
    r = runner.invoke(app, ["report", str(out)])
    assert r.exit_code == 0, r.output
    html = (out / "report.html").read_text()
    assert "sample &#x27;s2&#x27;: picture not drawn (ValueError: cannot frame this hand)" in html
    assert len(_images(html)) == 3 + 2  # the other two pictures are still there
