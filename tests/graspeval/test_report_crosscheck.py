"""The run report's simulation cross-check section and screening note (graspeval/report/crosscheck_section.py)."""

from __future__ import annotations

import json
import re
import shutil
from html import unescape
from pathlib import Path

import numpy as np
import pytest
from test_report import FACE_X, _images, _scene, _write

from graspeval.evaluate import EvaluateConfig, evaluate
from graspeval.physics.crosscheck import pearson
from graspeval.physics.mujoco_config import MUJOCO_CALIBRATION, MujocoConfig
from graspeval.report.crosscheck_section import (BENCHMARKS_PATH, STUDY_SCRIPT, STUDY_SECTION, calibrated_agreement,
                                                 calibration_sentence, calibration_status, crosscheck_blocks,
                                                 disagreeing_samples, read_screening_study, screening_note)
from graspeval.report.markdown import Callout, Paragraph, Table
from graspeval.report.run_report import write_report
from graspeval.report.rundir import RunData, load_run

# gap of the hand to the block's face (mm, as in test_report.GAPS) -> (SD protocol, convex hand, MuJoCo) in cm
SDS = {6: (0.5, 0.6, 0.4), 1: (3.0, 2.5, 0.8), -3: (1.0, 4.0, 5.0), -9: (6.0, 7.0, 9.0)}
SCREENING = "screening mode (--hand-geometry convex): test"
NUMBER = re.compile(r"\d+(?:\.\d+)?")


class CrosscheckSimulator:
    """Stand-in for the SD hook with all three SDs: s1 and s2 disagree (protocol vs MuJoCo), s0 and s3 agree."""

    def __init__(self, mode: str = "protocol", mujoco: dict | None = None):
        self.protocol = {"simulator": "fake-for-tests", "engines": ["pybullet", "mujoco"], "mode": mode,
                         "stable_threshold_cm": 2.0}
        if mujoco is not None:
            self.protocol["mujoco"] = mujoco
        self.mode = mode

    def __call__(self, hand_verts, hand_faces, model, pose):
        local = (hand_verts - pose[:3, 3]) @ pose[:3, :3]
        sd, convex, mujoco = SDS[int(round((local[:, 0].min() - FACE_X) * 1000))]
        if self.mode != "protocol":  # screening: sd_cm is the convex hand, as graspeval.physics.simulator does
            sd = convex
        return {"sd_cm": sd, "sd_convex_hand_cm": convex, "sd_mujoco_cm": mujoco}


def _study(path: Path, body: str) -> Path:
    path.write_text(f"# Benchmarks\n\n<!-- begin: other -->\n## other\n\n| a | 0.999 |\n<!-- end: other -->\n\n"
                    f"<!-- begin: {STUDY_SECTION} -->\n## {STUDY_SECTION}\n\n{body}\n<!-- end: {STUDY_SECTION} -->\n")
    return path


# the format scripts/sd_convex_study.py writes
STUDY_BODY = """Machine: 2026-12-12; 2 CPUs (nproc), Intel(R) Xeon(R) Processor; Python 3.11.7.

1000 synthetic grasps (uvmodel.data.grasps, seed 0) on 006_mustard_bottle, 025_mug; gravity along each \
grasp's own direction. SD protocol mean 1.37 cm.

| pair | n | stable/unstable agreement (2 cm) | Pearson r | mean abs diff cm | max abs diff cm |
|---|---|---|---|---|---|
| convex hand vs protocol (pybullet) | 996 | 0.917 | 0.684 | 0.41 | 12.06 |
| MuJoCo convex vs protocol | 994 | 0.873 | 0.552 | 0.77 | 9.45 |

Simulation failures: 4. Wall time of the SD run: 811 s (2 workers)."""


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    root = tmp_path_factory.mktemp("crosscheck")
    verts, poses = _scene()
    pred = _write(root / "pred.npz", verts, poses)
    evaluate(pred, root / "protocol", None, EvaluateConfig(progress=False), simulator=CrosscheckSimulator())
    evaluate(pred, root / "convex", None, EvaluateConfig(progress=False), simulator=CrosscheckSimulator(SCREENING))
    evaluate(pred, root / "calibrated", None, EvaluateConfig(progress=False),
             simulator=CrosscheckSimulator(mujoco=MujocoConfig().to_dict()))
    return root


def _section(html: str) -> str:
    start = html.index("<h2>Simulation cross-check</h2>")
    return html[start:html.index("<h2>", start + 10)]


def test_section_has_the_statistics_of_each_pair(runs):
    doc = json.loads((runs / "protocol" / "metrics.json").read_text())["sd_crosscheck"]
    assert doc["disagreeing_ids"] == ["s1", "s2"]
    section = _section((runs / "protocol" / "report.html").read_text())
    table = section[section.index('id="crosscheck"'):section.index("</table>")]
    rows = re.findall(r"<tr>(.*?)</tr>", table)[1:]
    assert len(rows) == 3
    sd = np.array([v for v in SDS.values()])
    for row, (ref, cmp_, wrong) in zip(rows, ((0, 1, 1), (1, 2, 1), (0, 2, 2))):
        cells = re.findall(r"<td[^>]*>(.*?)</td>", row)
        diff = np.abs(sd[:, cmp_] - sd[:, ref])
        assert cells[2:] == ["4", f"{(4 - wrong) / 4:.3f} ({4 - wrong}/4)", f"{pearson(sd[:, ref], sd[:, cmp_]):.3f}",
                             f"{diff.mean():.2f}", f"{diff.max():.2f}", str(wrong), "not measured"]
    assert "pybullet protocol vs MuJoCo convex hand" in rows[2] and "s1, s2" in section


def test_section_plots_and_pictures_the_disagreeing_samples(runs):
    run = load_run(runs / "protocol")
    picked = disagreeing_samples(run, 8)
    assert [s.sample_id for s in picked] == ["s2", "s1"]  # |MuJoCo - protocol| 4.0 cm, then 2.2 cm
    assert picked[0].caption() == ("s2 (036_wood_block): SD pybullet protocol 1.00 cm; SD pybullet convex hand "
                                   "4.00 cm; SD MuJoCo convex hand 5.00 cm")
    assert [s.sample_id for s in disagreeing_samples(run, 1)] == ["s2"]
    html = (runs / "protocol" / "report.html").read_text()
    section = _section(html)
    assert 'id="fig-crosscheck_scatter"' in section and len(_images(section)) == 1 + 2
    assert 'id="fig-disagree_1"' in section and picked[0].caption() in section
    md = (runs / "protocol" / "report.md").read_text()
    assert "## Simulation cross-check" in md and (runs / "protocol" / "report_files" / "disagree_2.png").is_file()
    assert "Screening mode" not in html  # a protocol run has no screening note


def test_section_says_why_when_there_is_no_crosscheck(tmp_path):
    off = RunData(tmp_path, {"protocol": {"simulation_status": "off", "simulation": None}}, ())
    blocks = crosscheck_blocks(off)
    assert len(blocks) == 2 and "Not simulated" in blocks[1].text and "off" in blocks[1].text
    rows = ({"sample_id": "s0", "status": "ok", "sd_cm": "0.5"},)
    alone = RunData(tmp_path, {"protocol": {"simulation_status": "on", "simulation": {"engines": ["pybullet"]}}}, rows)
    text = crosscheck_blocks(alone)[1].text
    assert "Not run" in text and "engines pybullet" in text and "--engines pybullet,mujoco" in text
    assert not any(isinstance(b, Table) for b in crosscheck_blocks(alone))


def _numbers_outside(text: str, source: str) -> list[str]:
    return [n for n in NUMBER.findall(text) if n not in NUMBER.findall(source)]


def test_screening_note_quotes_the_study_verbatim(runs, tmp_path):
    bench = _study(tmp_path / "benchmarks.md", STUDY_BODY)
    blocks = screening_note(load_run(runs / "convex"), bench)
    note = blocks[0]
    assert isinstance(note, Callout) and "screening mode" in note.title.lower()
    assert "convex hand vs protocol (pybullet): n 996, stable/unstable agreement (2 cm) 0.917" in note.text
    assert "0.917" in note.text and "0.684" in note.text and "12.06" in note.text and "0.873" in note.text
    assert str(bench) in note.text and _numbers_outside(note.text.replace(str(bench), ""), STUDY_BODY) == []
    table = blocks[1]
    assert table.rows[0] == ("convex hand vs protocol (pybullet)", "996", "0.917", "0.684", "0.41", "12.06")
    assert _numbers_outside(" ".join(table.header) + table.caption + str(table.rows), STUDY_BODY) == []
    assert screening_note(load_run(runs / "protocol"), bench) == []


@pytest.mark.parametrize("content", [None, "no section", "no table"])
def test_screening_note_says_pending_without_the_study(runs, tmp_path, content):
    bench = tmp_path / "benchmarks.md"
    if content == "no section":
        bench.write_text("# Benchmarks\n\n<!-- begin: other -->\n| x | 0.5 |\n<!-- end: other -->\n")
    elif content == "no table":
        _study(bench, "Measuring; 1000 grasps queued.")
    study, why = read_screening_study(bench)
    assert study is None and why
    (note,) = screening_note(load_run(runs / "convex"), bench)
    assert "not been measured yet" in note.text and STUDY_SCRIPT in note.text
    assert NUMBER.findall(note.text.replace(str(bench), "")) == []


def test_convex_run_report_opens_with_the_note(runs, tmp_path):
    out = tmp_path / "convex"
    shutil.copytree(runs / "convex", out)
    write_report(out, k_worst=2)  # the real reports/benchmarks.md: quoted or pending, never invented
    html = (out / "report.html").read_text()
    callout = html.index('class="callout"')
    assert callout < html.index("<ul>") and callout < html.index('id="headline"')
    study, _ = read_screening_study(BENCHMARKS_PATH)
    text = unescape(re.sub(r"<[^>]+>", " ", html[callout:html.index("</div>", callout)]))
    text = text.replace(str(BENCHMARKS_PATH), "")
    if study is None:
        assert "not been measured yet" in text and NUMBER.findall(text) == []
    else:
        assert _numbers_outside(text, " ".join([*study.header, *sum(study.rows, ()), *study.lines])) == []
    md = (out / "report.md").read_text()
    assert md.split("\n")[2].startswith("> **Screening mode")
    section = _section(html)
    # sd_cm is the convex hand here: one pair (pybullet convex vs MuJoCo), labelled as screening
    assert section.count("<tr>") == 2 and "pybullet convex hand (screening) vs MuJoCo convex hand" in section
    assert "Disagreeing samples: pybullet convex hand (screening) vs MuJoCo convex hand: s1." in section
    blocks = crosscheck_blocks(load_run(out))
    assert any(isinstance(b, Paragraph) and "says nothing about agreement with the protocol" in b.text for b in blocks)


def _cross_cells(html: str) -> list[list[str]]:
    section = _section(html)
    table = section[section.index('id="crosscheck"'):section.index("</table>")]
    return [re.findall(r"<td[^>]*>(.*?)</td>", row) for row in re.findall(r"<tr>(.*?)</tr>", table)[1:]]


def test_calibrated_run_states_the_measured_agreement_beside_every_crosscheck_number(runs):
    cal = MUJOCO_CALIBRATION
    html = (runs / "calibrated" / "report.html").read_text()
    rows = _cross_cells(html)
    assert [r[-1] for r in rows] == [f"{cal.geometry_agreement:.3f}",
                                     f"{cal.engine_agreement:.3f} (r {cal.engine_pearson_r:.3f})",
                                     f"{cal.protocol_agreement:.3f} (r {cal.protocol_pearson_r:.3f})"]
    assert calibration_sentence(load_run(runs / "calibrated")) in unescape(_section(html))
    headline = unescape(html[html.index('id="headline"'):])
    measured = f"on held-out calibration grasps: {cal.protocol_agreement:.3f} (r {cal.protocol_pearson_r:.3f})"
    assert headline.count(measured) == 2  # SD (MuJoCo) and engine agreement, in the headline or all metrics


def test_uncalibrated_or_old_runs_say_no_measured_agreement_applies(runs, tmp_path):
    old = load_run(runs / "protocol")  # records no MuJoCo parameters
    assert calibration_status(old)[0] is None and "predates" in calibration_status(old)[1]
    assert "none applies" in calibration_sentence(old) and calibrated_agreement(old, "engine") == "not measured"
    other = RunData(tmp_path, {"protocol": {"simulation": {"mujoco": MujocoConfig(margin_m=0.0).to_dict()}}}, ())
    cal, why = calibration_status(other)
    assert cal is None and "not the calibrated ones" in why
    assert NUMBER.findall(calibration_sentence(other)) == []
    same = RunData(tmp_path, {"protocol": {"simulation": {"mujoco": MujocoConfig().to_dict()}}}, ())
    assert calibration_status(same)[0] is MUJOCO_CALIBRATION


def test_a_run_on_another_mujoco_says_the_agreement_was_measured_on_the_calibrations(tmp_path):
    sim = {"protocol": {"simulation": {"mujoco": MujocoConfig().to_dict()}}}
    assert MUJOCO_CALIBRATION.mujoco_version  # recorded with the calibration
    same = RunData(tmp_path, {**sim, "versions": {"mujoco": MUJOCO_CALIBRATION.mujoco_version}}, ())
    other = RunData(tmp_path, {**sim, "versions": {"mujoco": "9.9.9"}}, ())
    unknown = RunData(tmp_path, sim, ())  # a run written before metrics.json recorded MuJoCo's version
    assert "measured with MuJoCo" not in calibration_sentence(same)
    assert "measured with MuJoCo" not in calibration_sentence(unknown)
    note = f"measured with MuJoCo {MUJOCO_CALIBRATION.mujoco_version}; this run used MuJoCo 9.9.9"
    assert note in calibration_sentence(other)


def test_the_scatter_reads_each_column_once_whatever_the_number_of_samples(tmp_path, monkeypatch):
    # the report of a 5,000-sample run spent 80 s here when every sample re-read the whole table
    from graspeval.report.crosscheck_section import _scatter

    calls = []
    real = RunData.values
    monkeypatch.setattr(RunData, "values", lambda self, *a, **k: calls.append(a) or real(self, *a, **k))
    counts = []
    for n in (10, 200):
        rng = np.random.default_rng(n)
        rows = tuple({"sample_id": f"s{i}", "status": "ok", "sd_cm": f"{rng.uniform(0, 5):.4f}",
                      "sd_mujoco_cm": f"{rng.uniform(0, 5):.4f}", "sd_convex_hand_cm": f"{rng.uniform(0, 5):.4f}"}
                     for i in range(n))
        calls.clear()
        blocks = _scatter(RunData(tmp_path, {}, rows), 2.0, False)
        assert len(blocks) == 1 and f"{n} samples with every SD" in blocks[0].caption
        counts.append(len(calls))
    assert counts[0] == counts[1] == 3
