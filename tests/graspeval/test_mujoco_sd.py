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


@pytest.mark.parametrize("mj", [MujocoConfig(), MujocoConfig(cone="pyramidal", friction=None)], ids=["default", "pyramidal"])
def test_box_pinched_between_plates_stays(mj):
    # the pyramidal cone with the calibrated friction 9 lets it creep (5.9 mm): the calibration's one-factor rows
    hv, hf, labels = two_plates()
    config = SimConfig(mujoco=mj)
    assert simulate_mujoco(hv, hf, box_parts(), np.eye(4), config, hand_labels=labels).sd_m < 0.005


def test_with_elliptic_cone_and_no_friction_the_pinched_box_slides():
    hv, hf, labels = two_plates()
    config = SimConfig(hand_friction=0.0, object_friction=0.0, mujoco=MujocoConfig(cone="elliptic", friction=None))
    assert simulate_mujoco(hv, hf, box_parts(), np.eye(4), config, hand_labels=labels).sd_m > 0.05


def test_bit_identical_runs():
    hv, hf, labels = two_plates()
    runs = [simulate_mujoco(hv, hf, box_parts(), np.eye(4), hand_labels=labels).sd_m for _ in range(3)]
    assert runs[0] == runs[1] == runs[2]


def test_mjcf_has_unit_mass_at_the_com_and_the_configured_friction():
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
    assert np.all(model.geom_friction[:, 0] == MujocoConfig().friction)
    protocol = mujoco.MjModel.from_xml_string(build_mjcf(convex_parts_from_labels(hv, _one(hv)), box_parts(), com, pose,
                                                         SimConfig(mujoco=MujocoConfig(friction=None))))
    assert np.all(protocol.geom_friction[:, 0] == 3.0)  # None: the protocol's hand and object friction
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


def _rotated_two_part_object():
    import trimesh

    box = trimesh.creation.box((0.05, 0.03, 0.04))
    v, f = np.asarray(box.vertices), np.asarray(box.faces, dtype=np.int32)
    from graspeval.geometry.decompose import ConvexPart

    parts = [ConvexPart(v + [0.0, 0.0, 0.01], f), ConvexPart(0.5 * v + [0.0, 0.0, -0.02], f)]
    pose = np.eye(4)
    pose[:3, :3] = trimesh.transformations.rotation_matrix(0.5, [0.2, 1, 0.3])[:3, :3]
    pose[:3, 3] = [0.01, -0.02, 0.4]
    return parts, pose, np.array([0.0, 0.001, 0.002])


def _pybullet_body(parts, pose, com, hand_geometry="concave"):
    """(3,) inertia diagonal, kg m^2, that pybullet gives the object body (one step simulated)."""
    from graspeval.physics.config import SimConfig
    from graspeval.physics.pybullet_sd import PybulletSession

    hv, hf = plate_below(gap=1.0)
    with PybulletSession(SimConfig(n_steps=1, hand_geometry=hand_geometry)) as session:
        session.simulate(hv, hf, parts, pose, object_com=com, hand_labels=_one(hv))
        p, cid = session._p, session._cid  # the world of the last sample is still there after simulate
        body = p.getNumBodies(physicsClientId=cid) - 1
        inertia = np.array(p.getDynamicsInfo(body, -1, physicsClientId=cid)[2])
    return inertia


def test_mujoco_object_body_is_the_pybullet_protocols():
    """Same body in both engines: identity orientation at the camera-frame COM, the parts in camera axes,
    Bullet's compound inertia (what pybullet itself gives the protocol's body)."""
    import mujoco

    from graspeval.physics.config import compound_inertia_diag, object_body_parts
    from graspeval.physics.hand_parts import convex_parts_from_labels

    parts, pose, com = _rotated_two_part_object()
    hv, hf = plate_below(gap=1.0)
    model = mujoco.MjModel.from_xml_string(build_mjcf(convex_parts_from_labels(hv, _one(hv)), parts, com, pose))
    body = model.body("object")
    np.testing.assert_allclose(model.body_pos[body.id], pose[:3, :3] @ com + pose[:3, 3], atol=1e-12)
    np.testing.assert_allclose(model.body_quat[body.id], [1.0, 0.0, 0.0, 0.0], atol=1e-12)
    protocol_inertia = _pybullet_body(parts, pose, com)
    np.testing.assert_allclose(model.body_inertia[body.id], protocol_inertia, rtol=1e-5)
    # the cross-check's pybullet run on the convex hand builds the same object body as the protocol run
    np.testing.assert_array_equal(_pybullet_body(parts, pose, com, "convex"), protocol_inertia)
    cam = np.concatenate([v for v, _ in object_body_parts(parts, com, pose[:3, :3])])
    model_axes = np.concatenate([p.vertices - com for p in parts])
    assert not np.allclose(model.body_inertia[body.id], compound_inertia_diag(model_axes, 1.0), rtol=1e-2)
    # the object's geoms, in the world, cover exactly the posed parts (as read back from pybullet's %f OBJ)
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    world = []
    for g in np.flatnonzero(model.geom_bodyid == body.id):
        mesh = model.geom_dataid[g]
        local = model.mesh_vert[model.mesh_vertadr[mesh]:model.mesh_vertadr[mesh] + model.mesh_vertnum[mesh]]
        world.append(local @ data.geom_xmat[g].reshape(3, 3).T + data.geom_xpos[g])
    expected = cam + model.body_pos[body.id]
    np.testing.assert_allclose(np.concatenate(world).min(0), expected.min(0), atol=1e-6)
    np.testing.assert_allclose(np.concatenate(world).max(0), expected.max(0), atol=1e-6)


def test_object_body_parts_are_what_pybullet_reads_back():
    from graspeval.physics.config import object_body_parts
    from graspeval.physics.objfile import read_back_f

    parts, pose, com = _rotated_two_part_object()
    body = object_body_parts(parts, com, pose[:3, :3])
    for (verts, faces), part in zip(body, parts):
        raw = (part.vertices - com) @ pose[:3, :3].T
        assert np.abs(verts - raw).max() <= 5e-7 and not np.array_equal(verts, raw)
        assert ["%f" % x for x in verts.ravel()] == ["%f" % x for x in raw.ravel()]
        np.testing.assert_array_equal(read_back_f(verts), verts)  # writing it again changes nothing
        np.testing.assert_array_equal(faces, part.faces)


MODEL_FIELDS = ("opt.timestep", "opt.gravity", "opt.cone", "opt.impratio", "opt.integrator", "body_pos", "body_quat",
                "body_mass", "body_inertia", "body_ipos", "body_iquat", "geom_friction", "geom_margin", "geom_solref",
                "geom_solimp", "geom_pos", "geom_quat", "geom_size", "geom_rbound", "geom_aabb", "mesh_vert",
                "mesh_vertadr", "mesh_graph", "mesh_pos", "mesh_quat", "jnt_type")


def _field(model, name):
    obj = model
    for part in name.split("."):
        obj = getattr(obj, part)
    return np.asarray(obj)


@pytest.mark.parametrize("friction", [None, 9.0])
def test_spec_compiles_to_the_model_of_the_mjcf_text(friction):
    """compile_scene builds the MjSpec directly; the model, and the simulation, are the MJCF text's, bit for bit."""
    import mujoco

    from graspeval.assets.hands import load_hand_model
    from graspeval.assets.objects import ObjectLibrary
    from graspeval.physics.hand_parts import hand_convex_parts
    from graspeval.physics.mujoco_sd import build_spec, step_model

    hand = load_hand_model("openhand-right")
    library = ObjectLibrary()
    parts, _, com = _rotated_two_part_object()
    real = library.convex_parts("025_mug")
    pose = _rotated_two_part_object()[1]
    hulls = hand_convex_parts(hand.v_template + [0.0, 0.0, 0.4], hand.faces, labels=np.argmax(hand.weights, axis=1))
    config = SimConfig(hand_geometry="convex", mujoco=MujocoConfig(friction=friction))
    for object_parts in (parts, real):
        text = mujoco.MjModel.from_xml_string(build_mjcf(hulls, object_parts, com, pose, config))
        spec = build_spec(hulls, object_parts, com, pose, config).compile()
        assert (spec.nmesh, spec.ngeom, spec.nbody) == (text.nmesh, text.ngeom, text.nbody)
        for name in MODEL_FIELDS:
            np.testing.assert_array_equal(_field(spec, name), _field(text, name), err_msg=name)
        for a, b in zip(step_model(spec, config), step_model(text, config)):
            np.testing.assert_array_equal(a, b)
