"""graspeval.assets.skinning: numpy LBS against analytic cases, a slow per-vertex reference and the torch layer."""

from __future__ import annotations

import numpy as np
import pytest

from graspeval.assets.skinning import axis_angle_to_rotmat, pca_to_axis_angle, skin_hand
from graspeval.assets.toyhand import toy_hand_model


@pytest.fixture(scope="module")
def model():
    return toy_hand_model("right", with_posedirs=True)


def _rotation(axis, angle):
    axis = np.asarray(axis, float) / np.linalg.norm(axis)
    k = np.array([[0, -axis[2], axis[1]], [axis[2], 0, -axis[0]], [-axis[1], axis[0], 0]])
    return np.eye(3) + np.sin(angle) * k + (1 - np.cos(angle)) * k @ k


def test_rodrigues_matches_the_axis_angle_formula():
    rng = np.random.default_rng(0)
    for _ in range(5):
        axis, angle = rng.standard_normal(3), rng.uniform(0, 3)
        np.testing.assert_allclose(axis_angle_to_rotmat(axis / np.linalg.norm(axis) * angle), _rotation(axis, angle),
                                   atol=1e-12)
    np.testing.assert_array_equal(axis_angle_to_rotmat(np.zeros((2, 3))), np.stack([np.eye(3)] * 2))


def test_rest_pose_is_the_shaped_template(model):
    betas = np.zeros((1, model.n_shape))
    betas[0, 0] = 1.5
    out = skin_hand(model, np.zeros((1, 16, 3)), betas, np.array([[0.1, 0.2, 0.3]]))
    shaped = model.v_template + 1.5 * model.shapedirs[:, :, 0]
    np.testing.assert_allclose(out.verts[0], shaped + [0.1, 0.2, 0.3], atol=1e-12)


def test_global_rotation_turns_the_hand_about_the_root_joint(model):
    aa = np.zeros((1, 16, 3))
    aa[0, 0] = [0.3, -0.5, 0.2]
    out = skin_hand(model, aa)
    root = model.J_regressor[0] @ model.v_template
    rot = axis_angle_to_rotmat(aa[0, 0])
    np.testing.assert_allclose(out.verts[0], (model.v_template - root) @ rot.T + root, atol=1e-12)


def _slow_lbs(model, aa, betas, transl):
    """One sample, one vertex at a time, each joint's transform rebuilt from the root."""
    v_shaped = model.v_template + np.einsum("s,vcs->vc", betas, model.shapedirs)
    joints = model.J_regressor @ v_shaped
    rots = [_rotation(a, np.linalg.norm(a)) if np.linalg.norm(a) > 0 else np.eye(3) for a in aa]
    feature = np.concatenate([(r - np.eye(3)).ravel() for r in rots[1:]])
    v_posed = v_shaped + (model.posedirs @ feature).reshape(-1, 3)

    def world(j):
        local = np.eye(4)
        local[:3, :3] = rots[j]
        parent = model.parents[j]
        local[:3, 3] = joints[j] - (joints[parent] if parent >= 0 else 0)
        return local if parent < 0 else world(parent) @ local

    transforms = []
    for j in range(16):
        w = world(j)
        t = w.copy()
        t[:3, 3] = w[:3, 3] - w[:3, :3] @ joints[j]
        transforms.append(t)
    out = np.empty_like(v_posed)
    for v in range(len(v_posed)):
        blend = sum(model.weights[v, j] * transforms[j] for j in range(16))
        out[v] = blend[:3, :3] @ v_posed[v] + blend[:3, 3] + transl
    return out


def test_matches_the_slow_reference(model):
    rng = np.random.default_rng(1)
    aa = 0.4 * rng.standard_normal((2, 16, 3))
    betas = rng.standard_normal((2, model.n_shape))
    transl = rng.standard_normal((2, 3))
    out = skin_hand(model, aa, betas, transl)
    for b in range(2):
        np.testing.assert_allclose(out.verts[b], _slow_lbs(model, aa[b], betas[b], transl[b]), atol=1e-12)
    assert out.joints.shape == (2, 21, 3)
    np.testing.assert_allclose(out.joints[:, 4], out.verts[:, model.tip_vertex_ids[0]])  # thumb tip


def test_matches_the_torch_hand_layer(model):
    torch = pytest.importorskip("torch")
    from uvmodel.hand.layer import HandLayer

    rng = np.random.default_rng(2)
    aa, betas, transl = 0.5 * rng.standard_normal((3, 16, 3)), rng.standard_normal((3, model.n_shape)), rng.standard_normal((3, 3))
    layer = HandLayer(model, dtype=torch.float64)
    ref = layer(torch.from_numpy(aa), torch.from_numpy(betas), torch.from_numpy(transl))
    out = skin_hand(model, aa, betas, transl)
    np.testing.assert_allclose(out.verts, ref.verts.numpy(), atol=1e-10)
    np.testing.assert_allclose(out.joints, ref.joints.numpy(), atol=1e-10)


def test_pca_and_bad_shapes(model):
    with pytest.raises(ValueError, match="has no PCA components"):
        pca_to_axis_angle(np.zeros((1, 6)), model)
    with pytest.raises(ValueError, match=r"axis_angle: expected shape \(B, 16, 3\), got \(1, 15, 3\)"):
        skin_hand(model, np.zeros((1, 15, 3)))
    with pytest.raises(ValueError, match=r"betas: expected shape \(2, <= \d+\)"):
        skin_hand(model, np.zeros((2, 16, 3)), np.zeros((3, 2)))
