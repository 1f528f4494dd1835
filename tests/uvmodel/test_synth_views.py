"""`uvmodel synth --views/--split/--elevation`: K cameras per grasp, grasps per split from their own seed."""

import json

import numpy as np
import pytest

from uvmodel.data.grasps import GraspSynthConfig
from uvmodel.data.scene import SceneConfig
from uvmodel.data.synth import SynthConfig, config_record, write_dataset
from uvmodel.data.synth_samples import SPLIT_SEED_OFFSET, grasp_seed, plan_samples

FAST = GraspSynthConfig(n_steps=30, max_rounds=3, oversample=1.0)
pytestmark = pytest.mark.usefixtures("isolated_cache")


def test_plan_groups_views_of_one_grasp():
    cfg = SynthConfig(n=7, views=3, objects=("a", "b"))
    assert plan_samples(cfg) == [("a", 0)] * 3 + [("b", 0)] * 3 + [("a", 1)]
    assert plan_samples(SynthConfig(n=4, objects=("a", "b"))) == [("a", 0), ("b", 0), ("a", 1), ("b", 1)]


def test_split_seeds_differ_and_old_configs_keep_their_record():
    seeds = {s: grasp_seed(SynthConfig(n=1, seed=3, split=s)) for s in SPLIT_SEED_OFFSET}
    assert len(set(seeds.values())) == 4 and seeds[""] == 3
    record = json.loads(config_record(SynthConfig(n=1)))
    assert "views" not in record and "split" not in record and "elevation_spread" not in record["scene"]
    assert json.loads(config_record(SynthConfig(n=1, views=2, split="val")))["views"] == 2
    with pytest.raises(ValueError, match="split: expected one of"):
        SynthConfig(n=1, split="dev")


@pytest.fixture(scope="module")
def views(tmp_path_factory):
    out = tmp_path_factory.mktemp("views")
    cfg = SynthConfig(n=3, size=48, seed=2, views=3, split="train", objects=("061_foam_brick",), grasp=FAST,
                      scene=SceneConfig(elevation_spread=0.3))
    write_dataset(out, cfg)
    return out


def _labels(out, i):
    with np.load(out / "labels" / f"{i:06d}.npz", allow_pickle=False) as lab:
        return {k: lab[k] for k in lab.files}


def test_views_show_the_same_grasp_from_cameras_about_gravity(views):
    labs = [_labels(views, i) for i in range(3)]
    # back in the object frame the hand is the same grasp in every view
    local = [(lab["hand_verts"] - lab["object_pose"][:3, 3]) @ lab["object_pose"][:3, :3] for lab in labs]
    assert np.allclose(local[0], local[1], atol=1e-5) and np.allclose(local[0], local[2], atol=1e-5)
    # the cameras differ: optical axes in the object frame, each turned about the gravity axis
    axes = np.stack([lab["object_pose"][:3, :3][2] for lab in labs])  # camera z in the object frame
    assert np.linalg.norm(axes[0] - axes[1]) > 0.05 and np.linalg.norm(axes[1] - axes[2]) > 0.05
    # with elevation, gravity stays image-down within the pitch range (and is recorded exactly)
    for lab in labs:
        g = lab["gravity"] / np.linalg.norm(lab["gravity"])
        assert g[1] > np.cos(0.3) - 1e-6 and abs(g[0]) < 1e-5
    assert "Views: 3 cameras per grasp" in (views / "card.md").read_text()
    assert "Split `train`: grasps synthesised with seed 1000002" in (views / "card.md").read_text()


def test_splits_share_no_grasp(views, tmp_path):
    other = SynthConfig(n=1, size=48, seed=2, split="val", objects=("061_foam_brick",), grasp=FAST)
    write_dataset(tmp_path / "val", other)
    a = _labels(views, 0)["hand_axis_angle"]
    b = _labels(tmp_path / "val", 0)["hand_axis_angle"]
    assert not np.allclose(a[1:], b[1:], atol=1e-3)  # finger articulation of another grasp
