"""Tests for uvmodel.hand: Rodrigues, LBS against a per-vertex loop, gradients, shapes, mirroring, poses."""

from __future__ import annotations

import numpy as np
import pytest
import torch
import trimesh
from scipy.spatial import cKDTree
from scipy.spatial.transform import Rotation

from graspeval import paths
from graspeval.assets.hands import load_hand_model
from graspeval.assets.toyhand import toy_hand_model
from uvmodel.hand import HandLayer, batch_rodrigues, named_pose

MIRROR_POSE = np.array([1.0, -1.0, -1.0])  # axis-angle of the mirrored rotation (x -> -x)
REAL = [paths.HANDS_DIR / f"openhand_{s}.npz" for s in ("right", "left")]
needs_real = pytest.mark.skipif(
    not all(p.is_file() for p in REAL),
    reason="assets/hands/openhand_{right,left}.npz not built yet (scripts/build_openhand.py)",
)


@pytest.fixture(scope="module")
def toy():
    return toy_hand_model("right", with_posedirs=True, with_pca=True)


@pytest.fixture(scope="module")
def layer64(toy):
    return HandLayer(toy, dtype=torch.float64)


def _random_pose(batch, scale=0.6, seed=0):
    rng = np.random.default_rng(seed)
    return torch.tensor(scale * rng.standard_normal((batch, 16, 3)))


def test_rodrigues_matches_scipy_and_is_smooth_at_zero():
    rng = np.random.default_rng(1)
    vecs = np.concatenate([rng.standard_normal((20, 3)) * 2.0, 1e-5 * rng.standard_normal((5, 3)), np.zeros((1, 3))])
    rot = batch_rodrigues(torch.tensor(vecs)).numpy()
    np.testing.assert_allclose(rot, Rotation.from_rotvec(vecs).as_matrix(), atol=1e-12)
    zero = torch.zeros(1, 3, dtype=torch.float64, requires_grad=True)
    (grad,) = torch.autograd.grad(batch_rodrigues(zero)[0, 2, 1], zero)
    np.testing.assert_allclose(grad.numpy(), [[1.0, 0.0, 0.0]])  # dR/dw at 0 is the skew basis
    for v in (zero, torch.full((2, 3), 3e-4, dtype=torch.float64, requires_grad=True),
              torch.tensor(vecs[:3], requires_grad=True)):
        assert torch.autograd.gradcheck(batch_rodrigues, (v,))
    with pytest.raises(ValueError, match=r"axis_angle: expected shape \(B, 3\), got \(2, 4\)"):
        batch_rodrigues(torch.zeros(2, 4))


def test_zero_pose_and_shape_give_the_template(toy):
    layer = HandLayer(toy)  # float32
    out = layer(torch.zeros(2, 16, 3))
    expected = torch.tensor(np.array(toy.v_template), dtype=torch.float32).expand(2, -1, -1)
    torch.testing.assert_close(out.verts, expected, rtol=0, atol=1e-7)
    joints = toy.topology().joints_from_vertices(toy.v_template[None])[0]
    torch.testing.assert_close(out.joints[1], torch.as_tensor(joints, dtype=torch.float32), rtol=0, atol=1e-6)
    assert out.verts.dtype == torch.float32 and out.joints.shape == (2, 21, 3)


def test_global_rotation_is_rigid_about_the_root(layer64, toy):
    pose = torch.zeros(1, 16, 3, dtype=torch.float64)
    pose[0, 0] = torch.tensor([0.3, -1.1, 0.5])
    transl = torch.tensor([[0.1, -0.2, 0.5]], dtype=torch.float64)
    out = layer64(pose, transl=transl)
    rot = Rotation.from_rotvec(pose[0, 0].numpy()).as_matrix()
    root = toy.J_regressor[0] @ toy.v_template
    rest_joints = toy.topology().joints_from_vertices(toy.v_template[None])[0]
    expected = (toy.v_template - root) @ rot.T + root + transl.numpy()
    np.testing.assert_allclose(out.verts[0].numpy(), expected, atol=1e-12)
    np.testing.assert_allclose(out.joints[0].numpy(), (rest_joints - root) @ rot.T + root + transl.numpy(), atol=1e-12)
    np.testing.assert_allclose(out.joints[0, 0].numpy(), root + transl[0].numpy(), atol=1e-12)


def _slow_lbs(toy, pose, betas, transl):
    """Per-vertex, per-joint loop with scipy rotations: the obviously correct reference."""
    v_shaped = toy.v_template + np.einsum("vcs,s->vc", toy.shapedirs, betas)
    joints = toy.J_regressor @ v_shaped
    rots = Rotation.from_rotvec(pose).as_matrix()
    feature = np.concatenate([(rots[j] - np.eye(3)).ravel() for j in range(1, 16)])
    v_posed = v_shaped + (toy.posedirs @ feature).reshape(-1, 3)
    world = []
    for j in range(16):
        local = np.eye(4)
        local[:3, :3] = rots[j]
        parent = toy.parents[j]
        local[:3, 3] = joints[j] - (joints[parent] if parent >= 0 else 0.0)
        world.append(local if parent < 0 else world[parent] @ local)
    verts = np.zeros_like(v_posed)
    for v in range(len(v_posed)):
        for j in range(16):
            moved = world[j][:3, :3] @ (v_posed[v] - joints[j]) + world[j][:3, 3]
            verts[v] += toy.weights[v, j] * moved
    posed_joints = np.array([w[:3, 3] for w in world])
    tips = verts[toy.tip_vertex_ids]
    return verts + transl, posed_joints + transl, tips + transl


def test_matches_slow_per_vertex_loop(layer64, toy):
    pose = _random_pose(2, seed=3)
    betas = torch.tensor([[0.5, -1.0], [1.5, 0.3]], dtype=torch.float64)
    transl = torch.tensor([[0.01, 0.02, 0.3], [-0.05, 0.0, 0.4]], dtype=torch.float64)
    out = layer64(pose, betas, transl)
    for b in range(2):
        verts, joints, tips = _slow_lbs(toy, pose[b].numpy(), betas[b].numpy(), transl[b].numpy())
        np.testing.assert_allclose(out.verts[b].numpy(), verts, atol=1e-12)
        fh = out.joints[b].numpy()
        np.testing.assert_allclose(fh[[0, 1, 2, 3]], joints[[0, 13, 14, 15]], atol=1e-12)  # wrist, thumb
        np.testing.assert_allclose(fh[[5, 9, 13, 17]], joints[[1, 4, 10, 7]], atol=1e-12)  # finger bases
        np.testing.assert_allclose(fh[[4, 8, 12, 16, 20]], tips, atol=1e-12)


def test_gradcheck_pose_shape_transl(layer64):
    pose = _random_pose(1, scale=0.4, seed=5).requires_grad_(True)
    betas = torch.tensor([[0.2, -0.4]], dtype=torch.float64, requires_grad=True)
    transl = torch.tensor([[0.01, -0.02, 0.3]], dtype=torch.float64, requires_grad=True)

    def fn(p, b, t):
        out = layer64(p, b, t)
        return out.verts, out.joints

    assert torch.autograd.gradcheck(fn, (pose, betas, transl), fast_mode=True)
    zero = torch.zeros(1, 16, 3, dtype=torch.float64, requires_grad=True)
    assert torch.autograd.gradcheck(lambda p: layer64(p).verts, (zero,), fast_mode=True)


def test_bad_shapes_raise_clear_errors(layer64):
    with pytest.raises(ValueError, match=r"axis_angle: expected shape \(B, 16, 3\), got \(2, 15, 3\)"):
        layer64(torch.zeros(2, 15, 3, dtype=torch.float64))
    with pytest.raises(ValueError, match=r"axis_angle: expected shape \(B, 16, 3\), got \(48,\)"):
        layer64(torch.zeros(48, dtype=torch.float64))
    with pytest.raises(ValueError, match=r"betas: expected shape \(2, 2\), got \(1, 2\)"):
        layer64(torch.zeros(2, 16, 3, dtype=torch.float64), torch.zeros(1, 2, dtype=torch.float64))
    with pytest.raises(ValueError, match=r"transl: expected shape \(2, 3\), got \(3,\)"):
        layer64(torch.zeros(2, 16, 3, dtype=torch.float64), transl=torch.zeros(3, dtype=torch.float64))
    with pytest.raises(ValueError, match="axis_angle: expected dtype torch.float64, got torch.float32"):
        layer64(torch.zeros(1, 16, 3))
    with pytest.raises(ValueError, match="axis_angle: expected a torch.Tensor, got ndarray"):
        layer64(np.zeros((1, 16, 3)))


def test_left_mirrors_right_exactly_on_the_toy():
    right = HandLayer(toy_hand_model("right", with_posedirs=True), dtype=torch.float64)
    left = HandLayer(toy_hand_model("left", with_posedirs=True), dtype=torch.float64)
    pose = _random_pose(3, seed=7)
    betas = torch.tensor([[0.3, 1.0]] * 3, dtype=torch.float64)
    out_r = right(pose, betas)
    out_l = left(pose * torch.tensor(MIRROR_POSE), betas)
    mirror = torch.tensor([-1.0, 1.0, 1.0], dtype=torch.float64)
    torch.testing.assert_close(out_l.verts, out_r.verts * mirror, rtol=0, atol=1e-12)
    torch.testing.assert_close(out_l.joints, out_r.joints * mirror, rtol=0, atol=1e-12)


def test_pca_to_axis_angle(layer64, toy):
    coeffs = torch.tensor(np.random.default_rng(2).standard_normal((2, 6)))
    orient = torch.tensor([[0.1, 0.2, 0.3], [0.0, 0.0, 0.0]], dtype=torch.float64)
    pose = layer64.pca_to_axis_angle(coeffs, orient)
    expected = coeffs.numpy() @ toy.hands_components[:6] + toy.hands_mean
    np.testing.assert_allclose(pose[:, 1:].reshape(2, 45).numpy(), expected, atol=1e-12)
    np.testing.assert_allclose(pose[:, 0].numpy(), orient.numpy())
    flat = layer64.pca_to_axis_angle(coeffs, add_mean=False)
    np.testing.assert_allclose(flat[:, 1:].reshape(2, 45).numpy(), expected - toy.hands_mean, atol=1e-12)
    with pytest.raises(ValueError, match="has no PCA components"):
        HandLayer(toy_hand_model("right")).pca_to_axis_angle(torch.zeros(1, 6))
    with pytest.raises(ValueError, match=r"coeffs: expected shape \(B, K\) with K <= 45"):
        layer64.pca_to_axis_angle(torch.zeros(1, 46, dtype=torch.float64))


def test_named_poses_on_the_toy(toy):
    layer = HandLayer(toy, dtype=torch.float64)
    left_model = toy_hand_model("left")
    palm_normal = np.array([0.0, 0.0, 1.0])  # the toy's palm faces +z
    flat = layer(torch.tensor(named_pose("flat", toy))[None])
    fist = layer(torch.tensor(named_pose("fist", toy))[None])
    for name in ("flat", "fist", "pinch"):
        np.testing.assert_allclose(named_pose(name, left_model), named_pose(name, toy) * MIRROR_POSE, atol=1e-12)
        closed = trimesh.Trimesh(layer(torch.tensor(named_pose(name, toy))[None]).verts[0].numpy(),
                                 layer.faces_closed, process=False)
        assert closed.is_watertight
    tips = [8, 12, 16, 20]  # index..little tips: curled towards the palm and the wrist
    assert np.all(fist.joints[0, tips, 2].numpy() > 0.01)
    assert np.all(np.linalg.norm(fist.joints[0, tips].numpy(), axis=1)
                  < 0.75 * np.linalg.norm(flat.joints[0, tips].numpy(), axis=1))
    assert palm_normal @ fist.joints[0, 4].numpy() > 0.01  # thumb tip towards the palm side
    pinch = layer(torch.tensor(named_pose("pinch", toy))[None]).joints[0].numpy()
    flat_gap = np.linalg.norm(flat.joints[0, 4] - flat.joints[0, 8]).item()
    assert np.linalg.norm(pinch[4] - pinch[8]) < 0.3 * flat_gap  # thumb tip goes to the index tip
    with pytest.raises(ValueError, match=r"pose: expected one of \['flat', 'fist', 'pinch'\], got 'wave'"):
        named_pose("wave", toy)


@pytest.fixture(scope="module")
def real_layers():
    return HandLayer("openhand-right", dtype=torch.float64), HandLayer("openhand-left", dtype=torch.float64)


@needs_real
def test_real_tips_and_watertight_poses(real_layers):
    for layer in real_layers:
        data = layer.data
        for name in ("flat", "fist", "pinch"):
            out = layer(torch.tensor(named_pose(name, data))[None])
            verts = out.verts[0].numpy()
            np.testing.assert_allclose(out.joints[0, [4, 8, 12, 16, 20]].numpy(), verts[data.tip_vertex_ids])
            closed = trimesh.Trimesh(verts, layer.faces_closed, process=False)
            assert closed.is_watertight and closed.is_winding_consistent, f"{data.name} {name}"
            assert closed.volume > 0
        pinch = layer(torch.tensor(named_pose("pinch", data))[None]).joints[0].numpy()
        assert np.linalg.norm(pinch[4] - pinch[8]) == pytest.approx(0.012, abs=1e-3)
        fist = layer(torch.tensor(named_pose("fist", data))[None]).joints[0].numpy()
        flat = layer(torch.tensor(named_pose("flat", data))[None]).joints[0].numpy()
        tips = [8, 12, 16, 20]  # curled fingertips end near the palm, far closer to the wrist
        assert np.all(np.linalg.norm(fist[tips], axis=1) < 0.6 * np.linalg.norm(flat[tips], axis=1))


@needs_real
def test_real_left_mirrors_right_within_a_millimetre(real_layers):
    right, left = real_layers
    mirror = np.array([-1.0, 1.0, 1.0])
    mirrored_template = right.data.v_template * mirror
    dist, match = cKDTree(left.data.v_template).query(mirrored_template)
    assert dist.max() < 1e-3, f"templates differ by {dist.max() * 1000:.2f} mm after mirroring"
    rng = np.random.default_rng(11)
    poses = np.stack([named_pose("fist", right.data), named_pose("pinch", right.data),
                      0.3 * rng.standard_normal((16, 3))])
    out_r = right(torch.tensor(poses))
    out_l = left(torch.tensor(poses * MIRROR_POSE))
    gap = np.linalg.norm(out_l.verts.numpy()[:, match] - out_r.verts.numpy() * mirror, axis=2)
    assert gap.max() < 1e-3, f"left vs mirrored right: {gap.max() * 1000:.2f} mm"
    # joints are regressed from each side's own vertices, so they mirror within the same tolerance
    assert np.abs(out_l.joints.numpy() - out_r.joints.numpy() * mirror).max() < 1e-3


@needs_real
def test_real_data_matches_loader(real_layers):
    right, _ = real_layers
    assert right.data is load_hand_model("openhand-right")
    assert right.n_shape == right.data.n_shape and right.faces.dtype == np.int32


def test_layer_follows_to_dtype(toy):
    layer = HandLayer(toy).to(torch.float64)
    assert layer.dtype == torch.float64
    out = layer(torch.zeros(1, 16, 3, dtype=torch.float64))
    assert out.verts.dtype == torch.float64


def test_forward_rotmat_equals_forward_with_rodrigues(layer64):
    """The rotation-matrix entry (MANO CNN's 6D output) poses exactly as the axis-angle one; shapes are checked."""
    pose = _random_pose(3, seed=5)
    betas = torch.tensor(np.random.default_rng(1).normal(size=(3, layer64.n_shape)))
    transl = torch.tensor([[0.1, -0.2, 0.5]] * 3, dtype=torch.float64)
    ref = layer64(pose, betas, transl)
    out = layer64.forward_rotmat(batch_rodrigues(pose.reshape(-1, 3)).view(3, 16, 3, 3), betas, transl)
    assert torch.allclose(out.verts, ref.verts, atol=1e-12) and torch.allclose(out.joints, ref.joints, atol=1e-12)
    with pytest.raises(ValueError, match=r"rotmat: expected shape \(B, 16, 3, 3\), got \(3, 16, 3\)"):
        layer64.forward_rotmat(pose)
