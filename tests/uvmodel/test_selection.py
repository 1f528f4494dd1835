"""Selection records (uvmodel.infer.selection): split fingerprints that recognise the test split by folder, subset,
ground truth or shared samples; the rule on analytic candidates; `uvmodel benchmark` refusing a record chosen on the
test split (exit 2, no traceback) and taking a valid record's settings; the table's sentence made from the record."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from graspeval.files import sha256_file
from uvmodel.infer import benchmark
from uvmodel.infer.benchmark_settings import resolve_settings
from uvmodel.infer.benchmark import BenchmarkConfig, BenchmarkError
from uvmodel.infer.benchmark_stats import _shown_selection
from uvmodel.infer.benchmark_table import _selection_lines
from uvmodel.infer.records import options_text
from uvmodel.infer.refine import RefineConfig
from uvmodel.infer.selection import (Candidate, SelectionError, apply_rule, read_selection, refuse_test_split,
                                     split_fingerprint, split_overlap, write_selection)

DEMO = Path("assets/demo")
REPO = Path(__file__).resolve().parents[2]
MODELS = {k: Path(f"assets/models/{k}_cpu.pt") for k in ("rgb2uv", "manocnn", "graspvae", "handonly")}


def _split(folder: Path, rows: slice, subset_of: str | None = None) -> Path:
    """folder/: index.json and gt.npz of the demo samples ``rows`` (``subset_of`` recorded when given)."""
    folder.mkdir(parents=True)
    index = json.loads((DEMO / "index.json").read_text())
    sub = {"samples": index["samples"][rows], **({"subset_of": subset_of} if subset_of else {})}
    (folder / "index.json").write_text(json.dumps(sub))
    with np.load(DEMO / "gt.npz", allow_pickle=False) as gt:
        np.savez(folder / "gt.npz", **{k: gt[k] if gt[k].ndim == 0 or k == "hand_faces" else gt[k][rows]
                                       for k in gt.files})
    return folder


@pytest.fixture(scope="module")
def splits(tmp_path_factory):
    root = tmp_path_factory.mktemp("splits")
    return {"test": split_fingerprint(DEMO, DEMO / "gt.npz"),
            "first": split_fingerprint(_split(root / "first", slice(0, 50)), root / "first" / "gt.npz"),
            "last": split_fingerprint(_split(root / "last", slice(50, None)), root / "last" / "gt.npz"),
            "sub": split_fingerprint(_split(root / "sub", slice(0, 8), str(DEMO.resolve())), root / "sub" / "gt.npz"),
            "copy": split_fingerprint(_split(root / "copy", slice(None)), root / "copy" / "gt.npz"),
            "root": root}


def test_a_split_is_recognised_by_folder_subset_ground_truth_or_shared_samples(splits):
    test = splits["test"]
    assert test["n_samples"] == 105 and len(test["sample_hashes"]) == 105 and test["subset_of"] is None
    assert split_overlap(test, test) == "the same folder"
    assert split_overlap(splits["sub"], test).startswith("both are (subsets of)")
    # a copy elsewhere (rewritten: other bytes) is the same samples
    assert split_overlap(splits["copy"], test) in ("the same ground-truth file (sha256)",
                                                   "105 of its 105 samples are in the test split (same ids, objects "
                                                   "and hands)")
    assert split_overlap(splits["first"], test) == "50 of its 50 samples are in the test split (same ids, objects and hands)"
    assert split_overlap(splits["first"], splits["last"]) is None  # two halves share nothing
    assert splits["first"]["samples_sha256"] != splits["last"]["samples_sha256"]


def test_sample_ids_alone_do_not_make_two_splits_the_same(tmp_path):
    """Another split that numbers its samples 000000... like the test split but holds other hands is not it."""
    other = _split(tmp_path / "other", slice(0, 5))
    with np.load(other / "gt.npz", allow_pickle=False) as gt:
        arrays = {k: gt[k] for k in gt.files}
    arrays["hand_verts"] = arrays["hand_verts"] + np.float32(0.001)
    np.savez(other / "gt.npz", **arrays)
    assert split_overlap(split_fingerprint(other, other / "gt.npz"), split_fingerprint(DEMO, DEMO / "gt.npz")) is None


def _record(path: Path, split: dict, value: str = "lr=0.01,max_steps=7,region='proximity'") -> Path:
    return write_selection(path, {"refine": {"value": value, "chosen_on": split, "rule": "r", "rule_text": "t",
                                             "criterion": ["pd_mm", "mpjpe_cm", "sd_cm"], "sd": "s"}})


def test_records_are_read_checked_and_merged(splits, tmp_path):
    good = _record(tmp_path / "a.json", splits["last"], "lr=0.01")
    assert read_selection([good])["refine"]["value"] == "lr=0.01"
    (tmp_path / "bad.json").write_text(json.dumps({"format": "x", "settings": {}}))
    with pytest.raises(SelectionError, match="not a selection record"):
        read_selection([tmp_path / "bad.json"])
    write_selection(tmp_path / "nofp.json", {"refine": {"value": "lr=1"}})
    with pytest.raises(SelectionError, match="no value or no split fingerprint"):
        read_selection([tmp_path / "nofp.json"])
    with pytest.raises(SelectionError, match="is also chosen by"):
        read_selection([good, _record(tmp_path / "b.json", splits["last"])])
    with pytest.raises(SelectionError, match="not a readable JSON"):
        read_selection([tmp_path / "missing.json"])
    refuse_test_split(read_selection([good]), splits["first"])  # disjoint halves: accepted
    with pytest.raises(SelectionError, match="setting 'refine' was chosen on .* 50 of its 50 samples"):
        refuse_test_split(read_selection([_record(tmp_path / "c.json", splits["first"])]), splits["test"])


def _ci(low, high):
    return {"mean": (low + high) / 2, "low": low, "high": high}


def test_the_rule_takes_the_lowest_pd_not_worse_than_z0_beyond_the_intervals():
    z0 = Candidate("max_steps=0", "max_steps=0", 3.0, 1.0, None, None)
    worse_pose = Candidate("a", "lr=1", 0.5, 1.4, _ci(0.1, 0.6), _ci(-0.2, 0.1))   # MPJPE worse: out
    worse_sd = Candidate("b", "lr=2", 1.0, 1.0, _ci(-0.1, 0.1), _ci(0.05, 0.4))   # SD worse: out when SD counts
    fine = Candidate("c", "lr=3", 2.0, 1.05, _ci(-0.02, 0.12), _ci(-0.3, 0.2))    # both hold 0: admissible
    chosen, verdicts = apply_rule([z0, worse_pose, worse_sd, fine], with_sd=True)
    assert chosen is fine
    by = {v["label"]: v for v in verdicts}
    assert by["a"]["excluded_because"].startswith("MPJPE worse") and not by["a"]["admissible"]
    assert by["b"]["excluded_because"].startswith("SD worse") and by["c"]["chosen"] and by["max_steps=0"]["admissible"]
    assert apply_rule([z0, worse_pose, worse_sd, fine], with_sd=False)[0] is worse_sd  # without SD: b's PD wins
    # nothing better than z_0: the rule chooses not to refine; a missing SD interval excludes when SD counts
    nosd = Candidate("d", "lr=4", 0.1, 1.0, _ci(-0.1, 0.1), None)
    assert apply_rule([z0, worse_pose, nosd], with_sd=True)[0] is z0
    tie = Candidate("e", "lr=5", 3.0, 0.9, _ci(-0.2, -0.1), _ci(-0.1, 0.1))
    assert apply_rule([z0, tie], with_sd=True)[0] is tie  # equal PD: the lower MPJPE
    with pytest.raises(SelectionError):
        apply_rule([worse_pose], with_sd=True)


def test_options_text_parses_back_to_the_same_settings():
    config = RefineConfig(lr=0.0123456789, max_steps=7, region="proximity")
    text = options_text(config)
    assert text == "lr=0.0123456789,max_steps=7,region=proximity"
    assert benchmark.parse_options(text, RefineConfig, "--refine") == config
    assert options_text(RefineConfig()) == ""


def test_benchmark_refuses_a_record_chosen_on_the_test_split(splits, tmp_path):
    """Same folder, a subset of it, or shared samples: refused before any work, naming the setting and why."""
    out = tmp_path / "out"
    for name, why in (("test", "the same folder"), ("sub", r"both are \(subsets of\)"), ("first", "50 of its 50")):
        rec = _record(tmp_path / f"{name}.json", splits[name])
        with pytest.raises(BenchmarkError, match=rf"setting 'refine' was chosen on .*{why}"):
            benchmark.run_benchmark(DEMO, Path("assets/models"), out, BenchmarkConfig(selection=(str(rec),)))
    assert not out.exists()
    # the command line: exit 2, one error, no traceback
    env = {**os.environ, "PYTHONPATH": str(REPO)}
    r = subprocess.run([sys.executable, "-m", "uvmodel", "benchmark", "--data", "assets/demo", "--models",
                        "assets/models", "--out", str(out), "--selection", str(tmp_path / "test.json")],
                       capture_output=True, text=True, env=env, cwd=REPO, timeout=300)
    assert r.returncode == 2 and "was chosen on" in r.stderr and "Traceback" not in r.stderr, r.stderr[-2000:]
    assert not out.exists()


def test_benchmark_takes_a_valid_record_and_says_which_split_chose_what(splits, tmp_path):
    rec = _record(tmp_path / "val.json", splits["last"], "lr=0.01,max_steps=7,region=proximity")
    gt = DEMO / "gt.npz"
    # a first-50 test split against a record chosen on the other 55: accepted, the record's refine is used
    test_data = splits["root"] / "first"
    config, doc = resolve_settings(BenchmarkConfig(selection=(str(rec),)), test_data, test_data / "gt.npz",
                                   MODELS, False)
    assert config.refine == "lr=0.01,max_steps=7,region=proximity" and config.fit == ""
    entry = doc["settings"]["refine"]
    assert entry["chosen_on"]["gt_sha256"] == splits["last"]["gt_sha256"] and entry["rule"] == "r"
    assert doc["settings"]["fit"] == {"value": "", "chosen_on": None, "source": "uvmodel fit's defaults"}
    assert doc["settings"]["checkpoints"]["chosen_on"] is None and "same_graspvae" not in entry
    # a record made with another GraspVAE: used, and the table says so
    other = write_selection(tmp_path / "vae.json", {"refine": {"value": "lr=0.01", "chosen_on": splits["last"],
                                                               "vae_sha256": "0" * 64}})
    _, odoc = resolve_settings(BenchmarkConfig(selection=(str(other),)), test_data, test_data / "gt.npz", MODELS,
                               False)
    assert odoc["settings"]["refine"]["same_graspvae"] is False
    same = write_selection(tmp_path / "same.json", {"refine": {"value": "lr=0.01", "chosen_on": splits["last"],
                                                              "vae_sha256": sha256_file(MODELS["graspvae"])}})
    _, sdoc = resolve_settings(BenchmarkConfig(selection=(str(same),)), test_data, test_data / "gt.npz", MODELS,
                               False)
    assert sdoc["settings"]["refine"]["same_graspvae"] is True
    assert "chosen with another GraspVAE checkpoint" in "\n".join(_selection_lines(_shown_selection(tmp_path, odoc)))
    # the same setting written otherwise is the same setting; another is refused
    same = BenchmarkConfig(selection=(str(rec),), refine="region=proximity,max_steps=7,lr=1e-2")
    assert resolve_settings(same, test_data, test_data / "gt.npz", MODELS, False)[0].refine == config.refine
    with pytest.raises(BenchmarkError, match="give one or the other"):
        resolve_settings(BenchmarkConfig(selection=(str(rec),), refine="lr=0.1"), test_data, test_data / "gt.npz",
                         MODELS, False)
    # a record of checkpoints must name the ones used (by sha256)
    write_selection(tmp_path / "ck.json", {"checkpoints": {"value": {"graspvae": "0" * 64}, "chosen_on": splits["last"]}})
    with pytest.raises(BenchmarkError, match=r"not the ones this run uses \(graspvae differ\)"):
        resolve_settings(BenchmarkConfig(selection=(str(tmp_path / "ck.json"),)), test_data, test_data / "gt.npz",
                         MODELS, False)
    # the table's words come from the record, not from a claim: chosen on the other split, and nothing for the rest
    lines = _selection_lines(_shown_selection(tmp_path, doc))
    text = "\n".join(lines)
    assert "- Hand+Object's refinement: `lr=0.01,max_steps=7,region=proximity`, chosen on `last` (55 samples" in text
    assert "by the rule r: t (criterion: pd_mm, mpjpe_cm, sd_cm; s)" in text
    assert "- MANO Fit's options: the defaults (uvmodel fit's defaults); no selection record names" in text
    assert "never used" not in text
    # without a record, the table says that nothing is recorded
    _, bare = resolve_settings(BenchmarkConfig(), DEMO, gt, MODELS, False)
    assert bare["settings"]["refine"]["value"] == benchmark.TABLE_REFINE
    text = "\n".join(_selection_lines(_shown_selection(tmp_path, bare)))
    assert "No setting of this table comes with a selection record" in text


def test_table_lines_name_a_checkpoints_record_without_simulation():
    """A checkpoints record (scripts/select_checkpoints.py) has a criterion but no "sd" entry: the table still says
    which split chose the files and by which rule."""
    from uvmodel.infer.benchmark_table import _selection_lines

    split = {"data": "/x/data/val", "n_samples": 645, "gt_sha256": "a" * 64}
    doc = {"test_split": {"data": "assets/demo", "n_samples": 105, "gt_sha256": "b" * 64},
           "settings": {"checkpoints": {"value": {"rgb2uv": "c" * 64}, "chosen_on": split, "rule": "lowest-val-mpjpe",
                                        "rule_text": "lowest MPJPE", "criterion": ["mpjpe_cm"], "file": "ck.json"}}}
    text = "\n".join(_selection_lines(doc))
    assert "chosen on `/x/data/val` (645 samples" in text and "(criterion: mpjpe_cm)" in text and "ck.json" in text
