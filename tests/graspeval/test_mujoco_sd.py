"""MuJoCo SD: exact free fall, resting and pinched boxes, determinism, typed errors, real-object smoke test."""

import numpy as np
import pytest

from graspeval.physics.config import MeshRejectedError, NonFiniteStateError, SimConfig, free_fall_distance
from graspeval.physics.mujoco_config import MujocoConfig
from graspeval.physics.mujoco_sd import build_mjcf, simulate_mujoco
from test_pybullet_sd import box_parts, far_hand, plate_below, two_plates



def _one(verts):
    return np.zeros(len(verts), int)


def test_free_fall_is_exactly_semi_implicit_euler():
    hv, hf = far_hand()
    result = simulate_mujoco(hv, hf, box_parts(), np.eye(4), hand_labels=_one(hv))
    expected = 9.8 * (1 / 240) ** 2 * 35 * 36 / 2
    assert free_fall_distance(SimConfig()) == pytest.approx(expected, abs=1e-12)
    assert result.sd_m == pytest.approx(expected, abs=1e-4)
    assert result.engine == "mujoco" and result.hand_geometry == "convex"


def test_box_resting_on_plate_stays():
    hv, hf = plate_below()
    assert simulate_mujoco(hv, hf, box_parts(), np.eye(4), hand_labels=_one(hv)).sd_m < 0.003


@pytest.mark.parametrize("cone", ["pyramidal", "elliptic"])
def test_box_pinched_between_plates_stays(cone):
    hv, hf, labels = two_plates()
    config = SimConfig(mujoco=MujocoConfig(cone=cone))
    assert simulate_mujoco(hv, hf, box_parts(), np.eye(4), config, hand_labels=labels).sd_m < 0.005


def test_with_elliptic_cone_and_no_friction_the_pinched_box_slides():
    hv, hf, labels = two_plates()
    config = SimConfig(hand_friction=0.0, object_friction=0.0, mujoco=MujocoConfig(cone="elliptic"))
    assert simulate_mujoco(hv, hf, box_parts(), np.eye(4), config, hand_labels=labels).sd_m > 0.05


def test_bit_identical_runs():
    hv, hf, labels = two_plates()
    runs = [simulate_mujoco(hv, hf, box_parts(), np.eye(4), hand_labels=labels).sd_m for _ in range(3)]
    assert runs[0] == runs[1] == runs[2]


def test_mjcf_has_unit_mass_at_the_com_and_protocol_friction():
    import mujoco

    hv, hf = plate_below()
    pose = np.eye(4)
    pose[:3, 3] = [0.0, -0.1, 0.3]
    com = np.array([0.005, 0.0, 0.0])
    from graspeval.physics.hand_parts import convex_parts_from_labels

    xml = build_mjcf(convex_parts_from_labels(hv, _one(hv)), box_parts(), com, pose)
    model = mujoco.MjModel.from_xml_string(xml)
    body = model.body("object")
    assert body.mass[0] == pytest.approx(1.0)
    np.testing.assert_allclose(body.ipos, 0.0, atol=1e-12)
    np.testing.assert_allclose(model.body_pos[body.id], pose[:3, 3] + com)
    assert np.all(model.geom_friction[:, 0] == 3.0)
    assert model.opt.timestep == pytest.approx(1 / 240)
    cone = {"pyramidal": mujoco.mjtCone.mjCONE_PYRAMIDAL, "elliptic": mujoco.mjtCone.mjCONE_ELLIPTIC}
    assert model.opt.cone == cone[MujocoConfig().cone]
    np.testing.assert_allclose(model.opt.gravity, [0.0, 9.8, 0.0])


def test_nan_hand_raises_typed_error():
    hv, hf = plate_below()
    hv[0, 0] = np.inf
    with pytest.raises(NonFiniteStateError):
        simulate_mujoco(hv, hf, box_parts(), np.eye(4))


def test_flat_hand_without_volume_is_rejected():
    hv, hf = plate_below()
    hv[:, 1] = 0.5  # every vertex in one plane
    with pytest.raises(MeshRejectedError, match="no solid convex part"):
        simulate_mujoco(hv, hf, box_parts(), np.eye(4), hand_labels=_one(hv))


def test_openhand_and_real_object_apart_fall_freely():
    from graspeval.assets.hands import load_hand_model
    from graspeval.assets.objects import ObjectLibrary

    hand = load_hand_model("openhand-right")
    library = ObjectLibrary()
    pose = np.eye(4)
    pose[:3, 3] = [0.0, 0.0, 0.6]
    result = simulate_mujoco(hand.v_template, hand.faces, library.convex_parts("006_mustard_bottle"), pose,
                             object_com=library.get("006_mustard_bottle").vertices.mean(axis=0),
                             hand_labels=np.argmax(hand.weights, axis=1))
    assert result.sd_m == pytest.approx(free_fall_distance(SimConfig()), abs=1e-4)
