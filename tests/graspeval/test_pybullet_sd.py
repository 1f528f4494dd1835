"""pybullet SD: analytic free fall, resting and pinched boxes, determinism, session reuse, typed errors."""

import json

import numpy as np
import pytest
import trimesh

from graspeval.physics.config import (
    LaunchedAwayError,
    NonFiniteStateError,
    SimConfig,
    SimResult,
    SimulationError,
    free_fall_distance,
)
from graspeval.geometry.decompose import ConvexPart
from graspeval.physics.pybullet_sd import PYBULLET_LINEAR_DAMPING, PybulletSession, simulate_pybullet

BOX_HALF = 0.025  # m


def _mesh(extents, offset):
    box = trimesh.creation.box(extents)
    return np.asarray(box.vertices) + offset, np.asarray(box.faces, dtype=np.int32)


def box_parts():
    v, f = _mesh((2 * BOX_HALF,) * 3, (0, 0, 0))
    return [ConvexPart(v, f)]


def plate_below(gap=0.0):
    """A 30 x 1 x 30 cm plate whose top face touches the box's bottom (+y is down) plus ``gap``."""
    return _mesh((0.3, 0.01, 0.3), (0, BOX_HALF + 0.005 + gap, 0))


def two_plates(overlap=0.001):
    """Two vertical plates at -x and +x pressing ``overlap`` metres into the box."""
    a, f = _mesh((0.01, 0.2, 0.2), (0, 0, 0))
    shift = BOX_HALF + 0.005 - overlap
    verts = np.concatenate([a + [-shift, 0, 0], a + [shift, 0, 0]])
    return verts, np.concatenate([f, f + 8]), np.repeat([0, 1], 8)


def far_hand():
    return plate_below(gap=1.0)


def test_free_fall_matches_semi_implicit_euler_with_bullet_damping():
    hv, hf = far_hand()
    result = simulate_pybullet(hv, hf, box_parts(), np.eye(4))
    k = PYBULLET_LINEAR_DAMPING  # Bullet multibody damping: v += dt (g - k v - k |v| v)
    assert result.sd_m == pytest.approx(free_fall_distance(SimConfig(), k, k), abs=1e-8)
    assert result.sd_m == pytest.approx(free_fall_distance(SimConfig()), abs=1e-3)  # undamped 10.72 cm
    assert result.com_end[1] > 0.1  # fell along +y


def test_gravity_axis_and_value_are_configurable():
    hv, hf = far_hand()
    config = SimConfig(gravity_axis=(0.0, 0.0, -2.0), gravity=4.9)
    result = simulate_pybullet(hv, hf, box_parts(), np.eye(4), config)
    k = PYBULLET_LINEAR_DAMPING
    assert result.sd_m == pytest.approx(free_fall_distance(config, k, k), abs=1e-4)
    assert result.com_end[2] < -0.05


@pytest.mark.parametrize("geometry", ["concave", "convex"])
def test_box_resting_on_plate_stays(geometry):
    hv, hf = plate_below()
    result = simulate_pybullet(hv, hf, box_parts(), np.eye(4), SimConfig(hand_geometry=geometry),
                               hand_labels=np.zeros(len(hv), int))
    assert result.sd_m < 0.003


@pytest.mark.parametrize("geometry", ["concave", "convex"])
def test_box_pinched_between_plates_stays(geometry):
    hv, hf, labels = two_plates()
    result = simulate_pybullet(hv, hf, box_parts(), np.eye(4), SimConfig(hand_geometry=geometry),
                               hand_labels=labels)
    assert result.sd_m < 0.005


def test_without_friction_the_pinched_box_slides():
    hv, hf, labels = two_plates()
    config = SimConfig(hand_friction=0.0, object_friction=0.0)
    assert simulate_pybullet(hv, hf, box_parts(), np.eye(4), config).sd_m > 0.05


def test_bit_identical_runs_and_session_reuse_matches_fresh_client():
    hv, hf, _ = two_plates()
    pose = np.eye(4)
    fresh = [simulate_pybullet(hv, hf, box_parts(), pose).sd_m for _ in range(2)]
    with PybulletSession() as session:
        reused = [session.simulate(hv, hf, box_parts(), pose, object_key="box").sd_m for _ in range(3)]
        other = session.simulate(*plate_below(), box_parts(), pose, object_key="box").sd_m
        again = session.simulate(hv, hf, box_parts(), pose, object_key="box").sd_m
    assert fresh[0] == fresh[1] == reused[0] == reused[1] == reused[2] == again
    assert other == simulate_pybullet(*plate_below(), box_parts(), pose).sd_m


def test_object_pose_and_com_are_honoured():
    hv, hf = far_hand()
    pose = np.eye(4)
    pose[:3, :3] = trimesh.transformations.rotation_matrix(0.7, [1, 1, 0])[:3, :3]
    pose[:3, 3] = [0.1, -0.2, 0.5]
    com = np.array([0.01, 0.0, 0.0])
    result = simulate_pybullet(hv, hf, box_parts(), pose, object_com=com)
    np.testing.assert_allclose(result.com_start, pose[:3, :3] @ com + pose[:3, 3])


def test_nan_hand_raises_typed_error():
    hv, hf = plate_below()
    hv[3, 1] = np.nan
    with pytest.raises(NonFiniteStateError, match="non-finite state"):
        simulate_pybullet(hv, hf, box_parts(), np.eye(4))


def test_launched_object_raises_typed_error():
    hv, hf = far_hand()
    with pytest.raises(LaunchedAwayError, match="launched away"):
        simulate_pybullet(hv, hf, box_parts(), np.eye(4), SimConfig(gravity=1000.0))


def test_bad_shapes_raise_value_error():
    hv, hf = plate_below()
    with pytest.raises(ValueError, match="object_pose"):
        simulate_pybullet(hv, hf, box_parts(), np.eye(3))
    with pytest.raises(ValueError, match="hand_faces"):
        simulate_pybullet(hv, hf + 100, box_parts(), np.eye(4))
    assert issubclass(NonFiniteStateError, SimulationError)


def test_result_round_trips_through_json():
    hv, hf = plate_below()
    result = simulate_pybullet(hv, hf, box_parts(), np.eye(4))
    data = json.loads(json.dumps(result.to_dict()))
    assert SimResult.from_dict(data) == result
    assert data["engine"] == "pybullet" and data["n_steps"] == 35


def test_openhand_and_real_object_apart_fall_freely():
    from graspeval.assets.hands import load_hand_model
    from graspeval.assets.objects import ObjectLibrary

    hand = load_hand_model("openhand-right")
    library = ObjectLibrary()
    pose = np.eye(4)
    pose[:3, 3] = [0.5, 0.0, 0.0]  # half a metre beside the hand
    com = library.get("061_foam_brick").vertices.mean(axis=0)
    k = PYBULLET_LINEAR_DAMPING
    for geometry in ("concave", "convex"):
        result = simulate_pybullet(hand.v_template, hand.faces, library.convex_parts("061_foam_brick"),
                                   pose, SimConfig(hand_geometry=geometry), object_com=com,
                                   hand_labels=np.argmax(hand.weights, axis=1))
        assert result.sd_m == pytest.approx(free_fall_distance(SimConfig(), k, k), abs=1e-4)


def _reference_body_sd(hv, hf, parts, pose, com):
    """obman_train's construction with ``parts`` as the V-HACD output: fresh client, OBJ files with %f read by
    fileName, compound at the vertex mean with identity orientation, Bullet's own inertia."""
    import tempfile
    from pathlib import Path

    import pybullet as p

    rot, com_cam = pose[:3, :3], pose[:3, :3] @ com + pose[:3, 3]
    cid = p.connect(p.DIRECT)
    with tempfile.TemporaryDirectory() as tmp:
        hand_file, obj_file = Path(tmp) / "h.obj", Path(tmp) / "o.obj"
        hand_file.write_text("".join("v %f %f %f\n" % tuple(v) for v in hv)
                             + "".join("f %d %d %d\n" % tuple(f) for f in hf + 1))
        lines, first = [], 1
        for k, part in enumerate(parts):
            lines += [f"o convex_{k}\n"] + ["v %f %f %f\n" % tuple(v) for v in (part.vertices - com) @ rot.T]
            lines += ["f %d %d %d\n" % tuple(f) for f in part.faces + first]
            first += len(part.vertices)
        obj_file.write_text("".join(lines))
        p.setPhysicsEngineParameter(enableFileCaching=0, numSolverIterations=150, fixedTimeStep=1 / 240,
                                    physicsClientId=cid)
        p.setGravity(0, 9.8, 0, physicsClientId=cid)
        hand = p.createMultiBody(0, p.createCollisionShape(p.GEOM_MESH, fileName=str(hand_file),
                                                           flags=p.GEOM_FORCE_CONCAVE_TRIMESH, physicsClientId=cid),
                                 physicsClientId=cid)
        p.changeDynamics(hand, -1, lateralFriction=3, restitution=0, physicsClientId=cid)
        obj = p.createMultiBody(1, p.createCollisionShape(p.GEOM_MESH, fileName=str(obj_file), physicsClientId=cid),
                                basePosition=com_cam.tolist(), physicsClientId=cid)
        p.changeDynamics(obj, -1, lateralFriction=3, restitution=0.5, physicsClientId=cid)
        inertia = np.array(p.getDynamicsInfo(obj, -1, physicsClientId=cid)[2])
        for _ in range(35):
            p.stepSimulation(physicsClientId=cid)
        end = np.array(p.getBasePositionAndOrientation(obj, physicsClientId=cid)[0])
    p.disconnect(physicsClientId=cid)
    return float(np.linalg.norm(end - com_cam)), inertia


def test_object_body_is_built_as_the_reference_builds_it():
    from graspeval.physics.config import compound_inertia_diag

    hv, hf, _ = two_plates(overlap=0.002)
    v, f = _mesh((0.05, 0.03, 0.04), (0, 0, 0))
    parts = [ConvexPart(v + [0.0, 0.0, 0.01], f), ConvexPart(0.5 * v + [0.0, 0.0, -0.02], f)]
    pose = np.eye(4)
    pose[:3, :3] = trimesh.transformations.rotation_matrix(0.5, [0.2, 1, 0.3])[:3, :3]
    com = np.array([0.0, 0.001, 0.002])
    expected, inertia = _reference_body_sd(hv, hf, parts, pose, com)
    with PybulletSession() as session:
        runs = [session.simulate(hv, hf, parts, pose, object_key="o", object_com=com).sd_m for _ in range(2)]
        session.simulate(*plate_below(), box_parts(), np.eye(4), object_key="box")
        runs.append(session.simulate(hv, hf, parts, pose, object_key="o", object_com=com).sd_m)
    assert runs == [expected] * 3  # the world is reset before each sample: history does not matter
    # Bullet's compound inertia: the AABB of all parts in the camera axes (identity orientation), + 2 mm per side
    cam = np.concatenate([np.round((p.vertices - com) @ pose[:3, :3].T, 6) for p in parts])
    np.testing.assert_allclose(compound_inertia_diag(cam, 1.0), inertia, rtol=1e-5)
    model_axes = np.concatenate([p.vertices - com for p in parts])
    assert not np.allclose(compound_inertia_diag(model_axes, 1.0), inertia, rtol=1e-2)


def test_zero_area_faces_are_no_surface():
    from graspeval.physics.config import MeshRejectedError
    from graspeval.physics.pybullet_sd import ERR_NO_SURFACE

    hv, hf, _ = two_plates()
    held = simulate_pybullet(hv, hf, box_parts(), np.eye(4))
    # the same plates plus faces on one vertex and on one edge: the same scene, bit for bit
    extra = np.concatenate([hf, [[0, 0, 0], [1, 1, 2], [3, 4, 4]]]).astype(np.int32)
    again = simulate_pybullet(hv, extra, box_parts(), np.eye(4))
    assert again.sd_m == held.sd_m and np.array_equal(again.com_end, held.com_end)
    # a hand collapsed onto one point inside the box would otherwise push it about as a point contact
    with pytest.raises(MeshRejectedError, match=ERR_NO_SURFACE[:20]):
        simulate_pybullet(np.zeros_like(hv) + [0.01, 0.0, 0.0], hf, box_parts(), np.eye(4))
