"""Grasp synthesis' SD rule is pinned: a fixed grasp's SD equals the value the demo split was made with,
whatever graspeval's default SD protocol does."""

import dataclasses
from pathlib import Path

import numpy as np
import pytest

from uvmodel.data.grasp_checks import SDSimulator
from uvmodel.data.synth_sd import SYNTH_SD_RULE, SynthSDRule

DEMO = Path(__file__).resolve().parents[2] / "assets" / "demo"
# Demo sample 000000 (its labels: hand in camera frame, object pose, gravity), taken back into the object frame,
# simulated by uvmodel's SDSimulator of commit aa5ff49 (graspeval's PybulletSession of then, the code that made
# assets/demo): PYTHONPATH=<git archive aa5ff49 graspeval uvmodel assets> with this repository's .venv, the
# same arithmetic as _grasp() below. graspeval's default protocol at 97dad01 gives 0.0081671 m for this grasp.
RECORDED_SD_M = 0.01639091352717367
SAMPLE = "000000"


def _grasp():
    """(object model, open-hand faces, hand verts (V, 3) metres object frame, gravity (3,) object frame)."""
    from graspeval.assets.hands import load_topology
    from graspeval.assets.objects import ObjectLibrary

    with np.load(DEMO / "labels" / f"{SAMPLE}.npz") as lab:
        rot = lab["object_pose"][:3, :3].astype(np.float64)
        t = lab["object_pose"][:3, 3].astype(np.float64)
        verts = (lab["hand_verts"].astype(np.float64) - t) @ rot
        gravity = rot.T @ lab["gravity"].astype(np.float64)
        obj = ObjectLibrary().get(str(lab["object_id"]))
    return obj, load_topology("openhand-right").faces, verts, gravity


def test_synthesis_sd_of_a_demo_grasp_is_the_recorded_value():
    obj, faces, verts, gravity = _grasp()
    with SDSimulator(obj, faces) as sim:
        first = sim.sd(verts, gravity)
        again = sim.sd(verts, gravity)  # the object's shapes now come from the session's cache
    assert first == pytest.approx(RECORDED_SD_M, abs=1e-9)
    assert again == pytest.approx(RECORDED_SD_M, abs=1e-9)


def test_synthesis_sd_does_not_follow_graspevals_default(monkeypatch):
    """graspeval's SimConfig defaults and its PybulletSession changed: synthesis gives the same SD."""
    import graspeval.physics.config as config
    import graspeval.physics.pybullet_sd as pybullet_sd

    def no_session(*args, **kwargs):
        raise AssertionError("grasp synthesis must not use graspeval's default SD session")

    changed = dataclasses.replace(config.SimConfig(), n_steps=10, object_mass=0.1, object_friction=0.5)
    monkeypatch.setattr(config, "SimConfig", lambda *a, **k: changed)
    monkeypatch.setattr(pybullet_sd, "PybulletSession", no_session)
    obj, faces, verts, gravity = _grasp()
    with SDSimulator(obj, faces) as sim:
        assert sim.sd(verts, gravity) == pytest.approx(RECORDED_SD_M, abs=1e-9)


def test_the_rule_is_explicit_and_its_parameters_matter():
    assert SYNTH_SD_RULE == SynthSDRule()
    record = SYNTH_SD_RULE.to_dict()
    assert record["n_steps"] == 35 and record["solver_iterations"] == 150 and record["time_step"] == 1 / 240
    assert "aa5ff49" in record["source"] and "multibody" in record["body"]
    obj, faces, verts, gravity = _grasp()
    with SDSimulator(obj, faces, rule=dataclasses.replace(SYNTH_SD_RULE, n_steps=10)) as sim:
        assert abs(sim.sd(verts, gravity) - RECORDED_SD_M) > 1e-4
