"""Six-direction stability on custom hands whose answer is known without a simulator."""

from dataclasses import dataclass

import numpy as np
import pytest
import trimesh

from graspeval.geometry.decompose import ConvexPart
from graspeval.physics.config import SimConfig, free_fall_distance
from graspeval.physics.pybullet_sd import PYBULLET_LINEAR_DAMPING, simulate_pybullet
from graspeval.physics.stability import DIRECTION_KEYS, SixDirectionStability, gravity_axes

HALF = 0.025  # m, the box object's half side


def _box(extents, offset):
    box = trimesh.creation.box(extents)
    return np.asarray(box.vertices) + offset, np.asarray(box.faces, dtype=np.int32)


@dataclass
class BoxObject:
    """The object library's interface as the hook uses it: a 5 cm cube, one convex part."""

    object_id: str = "test_cube"

    def __post_init__(self):
        self.vertices, self.faces = _box((2 * HALF,) * 3, (0, 0, 0))

    def convex_parts(self, cache_dir=None):
        return [ConvexPart(self.vertices, self.faces)]


def _plates(sides, gap):
    """A custom hand of 1 cm thick 8 x 8 cm plates, one per side (+-1 along an axis), ``gap`` metres off the cube."""
    verts, faces = [], []
    for k, (axis, sign) in enumerate(sides):
        ext = np.full(3, 0.08)
        ext[axis] = 0.01
        centre = np.zeros(3)
        centre[axis] = sign * (HALF + 0.005 + gap)
        v, f = _box(ext, centre)
        verts.append(v)
        faces.append(f + 8 * k)
    return np.concatenate(verts), np.concatenate(faces)


ALL_SIDES = [(a, s) for a in range(3) for s in (1, -1)]
K = PYBULLET_LINEAR_DAMPING


def _run(hand, pose=np.eye(4), engines=("pybullet", "mujoco")):
    return SixDirectionStability(engines=engines)(hand[0], hand[1], BoxObject(), pose)


def test_gravity_axes_follow_the_object_frame():
    pose = np.eye(4)
    pose[:3, :3] = [[0.0, -1, 0], [1, 0, 0], [0, 0, 1]]  # model +x -> camera +y
    axes = gravity_axes(pose)
    np.testing.assert_allclose(axes[0], [0, 1, 0])
    np.testing.assert_allclose(axes[3], [1, 0, 0])  # model -y -> camera +x


def test_unsupported_object_falls_in_every_direction():
    hand = _box((0.01, 0.01, 0.01), (1.0, 1.0, 1.0))  # far away
    out = _run(hand)
    fall_bullet = 100 * free_fall_distance(SimConfig(), K, K)
    fall_mujoco = 100 * free_fall_distance(SimConfig())  # no damping: g dt^2 n (n + 1) / 2
    for k in DIRECTION_KEYS:
        assert out[f"disp6_{k}_cm"] == pytest.approx(fall_bullet, abs=1e-5)
        assert out[f"disp6_convex_hand_{k}_cm"] == pytest.approx(fall_bullet, abs=1e-5)
        assert out[f"disp6_mujoco_{k}_cm"] == pytest.approx(fall_mujoco, abs=1e-5)
    assert (out["stable6"], out["stable6_count"], out["stable6_mujoco"], out["stable6_count_mujoco"]) == (0, 0, 0, 0)
    assert out["stable6_error"] is None


@pytest.mark.parametrize("turned", [False, True])
def test_a_shelf_holds_in_exactly_one_direction(turned):
    # a plate under the cube (camera +y side): only gravity towards it is held; away from it the cube falls
    # freely; along the plate only the contact margin's small force presses it on, so it slides (> 2 cm)
    hand = _plates([(1, 1)], gap=0.0)
    pose = np.eye(4)
    if turned:  # the cube turned so that its model +x points at the plate
        pose[:3, :3] = [[0.0, -1, 0], [1, 0, 0], [0, 0, 1]]
    out = _run(hand, pose)
    held, away = ("px", "nx") if turned else ("py", "ny")
    bullet, mujoco = free_fall_distance(SimConfig(), K, K), free_fall_distance(SimConfig())
    for suffix, fall in (("", bullet), ("_convex_hand", bullet), ("_mujoco", mujoco)):
        assert out[f"stable6_count{suffix}"] == 1 and out[f"stable6{suffix}"] == 0
        assert out[f"disp6{suffix}_{held}_cm"] < 0.3
        assert out[f"disp6{suffix}_{away}_cm"] == pytest.approx(100 * fall, abs=1e-5)
        assert all(out[f"disp6{suffix}_{k}_cm"] > 5.0 for k in DIRECTION_KEYS if k != held)


def test_a_closed_cage_holds_in_all_six():
    out = _run(_plates(ALL_SIDES, gap=0.0005))
    for suffix in ("", "_convex_hand", "_mujoco"):
        assert (out[f"stable6{suffix}"], out[f"stable6_count{suffix}"]) == (1, 6)
        assert max(out[f"disp6{suffix}_{k}_cm"] for k in DIRECTION_KEYS) < 0.2


def test_the_down_direction_is_the_sd_scene_bit_for_bit():
    hand = _plates([(1, 1), (0, 1)], gap=0.001)
    out = _run(hand, engines=("pybullet",))
    sd = simulate_pybullet(hand[0], hand[1], BoxObject().convex_parts(), np.eye(4),
                           object_com=BoxObject().vertices.mean(axis=0))
    assert out["disp6_py_cm"] == 100.0 * sd.sd_m  # model +y = camera +y = the SD's gravity
    assert "stable6_mujoco" not in out and "stable6_convex_hand" not in out


def test_bad_options():
    with pytest.raises(ValueError, match="engines"):
        SixDirectionStability(engines=("bullet",))
    with pytest.raises(ValueError, match="--stability-threshold"):
        SixDirectionStability(threshold_cm=0.0)


def test_run_options_build_the_hook():
    from graspeval.runner.evaluation import RunConfig

    assert RunConfig().stability_hook("openhand-right") is None
    hook = RunConfig(stability="six", stability_steps=200, stability_threshold_cm=1.5, engines=("pybullet",),
                     hand_geometry="convex").stability_hook("openhand-right")
    assert hook.config.n_steps == 200 and hook.threshold_cm == 1.5 and hook.engines == ("pybullet",)
    assert hook.config.hand_geometry == "convex" and len(hook.hand_labels) == 1646
    assert hook.protocol["duration_s"] == pytest.approx(200 / 240) and "gravity_axis" not in hook.protocol["scene"]
    with pytest.raises(ValueError, match="--stability: expected one of off, six"):
        RunConfig(stability="four").stability_hook("openhand-right")
    with pytest.raises(ValueError, match="--stability-steps"):
        RunConfig(stability="six", stability_steps=0).stability_hook("openhand-right")
