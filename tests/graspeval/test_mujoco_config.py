"""MuJoCo cross-check parameters: validation, what reaches the MJCF, the calibrated verdicts, the calibration record."""

import json
from pathlib import Path

import numpy as np
import pytest

from graspeval.physics.config import SimConfig
from graspeval.physics.hand_parts import convex_parts_from_labels
from graspeval.physics.mujoco_config import MUJOCO_CALIBRATION, MujocoConfig
from graspeval.physics.mujoco_sd import build_mjcf, simulate_mujoco
from graspeval.physics.pybullet_sd import simulate_pybullet
from test_pybullet_sd import box_parts, plate_below, two_plates

RECORD = Path(__file__).resolve().parents[2] / "reports" / "mujoco_calibration.json"
STABLE_M = 0.02  # the cross-check's 2 cm threshold


def _model(config: SimConfig):
    import mujoco

    hv, hf = plate_below()
    hand = convex_parts_from_labels(hv, np.zeros(len(hv), int))
    return mujoco.MjModel.from_xml_string(build_mjcf(hand, box_parts(), np.zeros(3), np.eye(4), config))


@pytest.mark.parametrize("bad", [dict(cone="box"), dict(impratio=0.5), dict(margin_m=-0.001), dict(margin_m=0.1),
                                 dict(solref=(0.02,)), dict(solimp=(0.9, 0.95)), dict(friction=-1.0),
                                 dict(substeps=0), dict(substeps=1.5)])
def test_bad_values_are_refused_naming_the_field(bad):
    name = next(iter(bad)).split("_")[0]
    with pytest.raises(ValueError, match=f"mujoco {name}"):
        MujocoConfig(**bad)


def test_every_parameter_reaches_the_compiled_model():
    import mujoco

    mj = MujocoConfig(cone="pyramidal", impratio=2.0, margin_m=0.0015, solref=(0.03, 0.8),
                      solimp=(0.7, 0.8, 0.002), friction=1.5, substeps=2)
    model = _model(SimConfig(mujoco=mj))
    assert model.opt.cone == mujoco.mjtCone.mjCONE_PYRAMIDAL and model.opt.impratio == pytest.approx(2.0)
    assert model.opt.timestep == pytest.approx(1 / 480)
    np.testing.assert_allclose(model.geom_margin, 0.0015)
    np.testing.assert_allclose(model.geom_solref, [[0.03, 0.8]] * model.ngeom)
    np.testing.assert_allclose(model.geom_solimp[:, :3], [[0.7, 0.8, 0.002]] * model.ngeom)
    np.testing.assert_allclose(model.geom_friction[:, 0], 1.5)
    protocol = _model(SimConfig(hand_friction=2.0, object_friction=2.5, mujoco=MujocoConfig(friction=None)))
    assert sorted(protocol.geom_friction[:, 0]) == [2.0, 2.5]  # friction None: the protocol's values


def test_a_reconfigured_model_simulates_as_one_compiled_with_that_config():
    from graspeval.physics.mujoco_sd import compile_scene, configure_model, step_model

    hv, hf, labels = two_plates(overlap=-0.0005)
    other = SimConfig(mujoco=MujocoConfig(cone="pyramidal", margin_m=0.002, solimp=(0.9, 0.95, 0.001), substeps=2))
    model = compile_scene(hv, hf, box_parts(), np.eye(4), hand_labels=labels)
    configure_model(model, other)
    direct = simulate_mujoco(hv, hf, box_parts(), np.eye(4), other, hand_labels=labels)
    _, end, _ = step_model(model, other)
    assert tuple(end) == direct.com_end and direct.sd_m != simulate_mujoco(hv, hf, box_parts(), np.eye(4),
                                                                          hand_labels=labels).sd_m


def test_substeps_keep_the_simulated_time():
    hv, hf = plate_below(gap=1.0)  # far away: free fall
    one = simulate_mujoco(hv, hf, box_parts(), np.eye(4), SimConfig(mujoco=MujocoConfig(substeps=1)))
    four = simulate_mujoco(hv, hf, box_parts(), np.eye(4), SimConfig(mujoco=MujocoConfig(substeps=4)))
    t = 35 / 240
    assert four.sd_m == pytest.approx(9.8 * t * t / 2, rel=0.02) and one.sd_m > four.sd_m  # Euler overshoots less


def test_the_settings_are_recorded_with_the_run():
    from graspeval.physics.simulator import make_simulator

    doc = make_simulator("openhand-right").protocol
    assert doc["mujoco"] == MujocoConfig().to_dict() and json.loads(json.dumps(doc["mujoco"])) == doc["mujoco"]
    assert "scripts/mujoco_calibration.py" in doc["mujoco_calibration"]
    assert "mujoco_calibration" not in make_simulator("openhand-right", engines=("pybullet",)).protocol


def test_resting_box_is_stable_and_unsupported_box_falls_with_the_calibrated_parameters():
    hv, hf = plate_below()
    assert simulate_mujoco(hv, hf, box_parts(), np.eye(4)).sd_m < 0.002
    hv, hf = plate_below(gap=0.03)  # 3 cm below: it falls onto the plate, more than 2 cm
    assert simulate_mujoco(hv, hf, box_parts(), np.eye(4)).sd_m > STABLE_M


def test_a_box_held_in_the_contact_margin_is_stable_in_both_engines_and_falls_without_the_margin():
    # Plates 0.5 mm off the box on each side: Bullet's 1 mm hull margins (2 mm per pair) touch and
    # friction holds the box; MuJoCo holds it only through the calibrated margin.
    hv, hf, labels = two_plates(overlap=-0.0005)
    pyb = simulate_pybullet(hv, hf, box_parts(), np.eye(4), SimConfig(hand_geometry="convex"), hand_labels=labels)
    mj = simulate_mujoco(hv, hf, box_parts(), np.eye(4), hand_labels=labels)
    bare = simulate_mujoco(hv, hf, box_parts(), np.eye(4), SimConfig(mujoco=MujocoConfig(margin_m=0.0)),
                           hand_labels=labels)
    assert MujocoConfig().margin_m > 0.0005
    assert pyb.sd_m < STABLE_M and mj.sd_m < STABLE_M and bare.sd_m > 0.1


def test_calibration_record_is_the_default_and_matches_the_study_output():
    assert MUJOCO_CALIBRATION.config == MujocoConfig() and MUJOCO_CALIBRATION.applies_to(MujocoConfig().to_dict())
    assert not MUJOCO_CALIBRATION.applies_to(MujocoConfig(margin_m=0.0).to_dict())
    record = json.loads(RECORD.read_text())
    assert record["calibrated"] == MUJOCO_CALIBRATION.to_dict()
