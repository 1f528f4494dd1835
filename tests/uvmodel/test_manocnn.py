"""MANO CNN: the 6D rotation map, the network's output and wrist placement, tiny training (run folder, kill +
resume gives the same weights), `uvmodel predict` on its checkpoint, a user's MANO (joints only), CLI mistakes."""

from __future__ import annotations

import importlib.util
import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch
from scipy.spatial.transform import Rotation

from uvmodel.nets.manocnn import MANOCNN, MANOCNNConfig, MANOCNNOutput, hand_from_params, rot6d_to_rotmat
from uvmodel.checkpoint import load_checkpoint
from uvmodel.hand.layer import hand_layer_for
from uvmodel.train.commands import rgb2uv_datasets
from uvmodel.train.loop import TrainingInterrupted, train
from uvmodel.train.manocnn_task import MANOCNNTask
from uvmodel.train.presets import manocnn_preset, rgb2uv_preset
from uvmodel.uv.mapper import UVMapper

DEMO = Path("assets/demo")
REPO = Path(__file__).resolve().parents[2]


def test_rot6d_gives_rotations_identity_and_matches_its_own_columns():
    x = torch.tensor(np.random.default_rng(0).normal(size=(50, 6)))
    R = rot6d_to_rotmat(x)
    assert torch.allclose(R @ R.transpose(-1, -2), torch.eye(3, dtype=R.dtype).expand(50, 3, 3), atol=1e-12)
    assert torch.allclose(torch.linalg.det(R), torch.ones(50, dtype=R.dtype))
    # the first column is the normalised first vector; a rotation's own two columns give it back
    assert torch.allclose(R[:, :, 0], x[:, :3] / x[:, :3].norm(dim=1, keepdim=True))
    Q = torch.tensor(Rotation.random(7, random_state=2).as_matrix())
    assert torch.allclose(rot6d_to_rotmat(torch.cat([Q[:, :, 0], Q[:, :, 1]], dim=1)), Q, atol=1e-12)
    assert torch.equal(rot6d_to_rotmat(torch.tensor([[1.0, 0, 0, 0, 1, 0]])), torch.eye(3)[None])
    assert torch.autograd.gradcheck(rot6d_to_rotmat, (x[:4].clone().requires_grad_(True),))
    with pytest.raises(ValueError, match=r"x: expected shape \(\.\.\., 6\)"):
        rot6d_to_rotmat(x[:, :5])


def test_network_starts_at_rest_and_hand_sits_on_its_wrist():
    cfg = MANOCNNConfig("resnet18", 64, 9, 32)
    torch.manual_seed(0)
    net = MANOCNN(cfg).eval()
    out = net(torch.rand(2, 3, 64, 64), torch.tensor([[0.1, 0.0, 0.5], [0.0, 0.2, 0.6]]))
    assert out.rotmat.shape == (2, 16, 3, 3) and out.betas.shape == (2, 9) and out.wrist_uv.shape == (2, 2)
    assert torch.allclose(out.rotmat, torch.eye(3).expand(2, 16, 3, 3), atol=0.05)  # starts near the rest pose
    with pytest.raises(ValueError, match=r"image: expected shape \(B, 3, 64, 64\)"):
        net(torch.rand(2, 3, 32, 32), torch.zeros(2, 3))
    layer = hand_layer_for("openhand-right")
    K = torch.tensor([[100.0, 0, 32], [0, 100.0, 32], [0, 0, 1]]).expand(2, 3, 3)
    params = MANOCNNOutput(out.rotmat, out.betas, torch.zeros(2, 2), torch.tensor([0.05, -0.02]))
    centre = torch.tensor([[0.0, 0.0, 0.40], [0.0, 0.0, 0.50]])
    hand = hand_from_params(layer, params, K, 64, "object", centre)
    # (u, v) = (0, 0) is the crop centre, on the optical axis of this K: the wrist is at (0, 0, depth)
    assert torch.allclose(hand.joints[:, 0], torch.tensor([[0.0, 0.0, 0.45], [0.0, 0.0, 0.48]]), atol=1e-6)
    assert torch.allclose(hand.root_depth, torch.tensor([0.45, 0.48]))
    gt = hand_from_params(layer, params, K, 64, "gt", centre, torch.tensor([0.3, 0.3]))
    assert torch.allclose(gt.joints[:, 0, 2], torch.tensor([0.3, 0.3]))
    with pytest.raises(ValueError, match="needs the ground-truth wrist depth"):
        hand_from_params(layer, params, K, 64, "gt", centre)


def test_presets_share_rgb2uvs_backbone_crop_and_loop():
    for name in ("paper", "cpu", "tiny"):
        m, r = manocnn_preset(name, 9), rgb2uv_preset(name)
        assert (m.net.backbone, m.net.image_size, m.net.root) == (r.net.backbone, r.net.image_size, r.net.root)
        assert m.train == r.train and m.augment == r.augment
    assert manocnn_preset("cpu", 10, root="gt").net.root == "gt"


def _setup(seed=0, layer=None):
    layer = layer or hand_layer_for("openhand-right")
    p = manocnn_preset("tiny", layer.n_shape, seed=seed)
    task = MANOCNNTask(p.net, layer, "openhand-right", preset="tiny")
    train_set, val_set = rgb2uv_datasets(p.rgb2uv, p.augment, DEMO, DEMO, seed,
                                         UVMapper("openhand-right", p.rgb2uv.uv_resolution))
    return p, task, train_set, torch.utils.data.Subset(val_set, [0, 1, 2, 3])


def _weights(run: Path) -> dict:
    return load_checkpoint(run / "last.pt", "manocnn")["model"]


def test_tiny_run_writes_its_folder_and_resumes_to_the_same_weights(tmp_path):
    p, task, train_set, val_set = _setup()
    quiet = dict(progress=False, log=lambda m: None)
    summary = train(task, train_set, val_set, p.train, tmp_path / "whole", **quiet)
    run = tmp_path / "whole"
    assert summary.epochs_run == 2 and summary.steps_run == 6
    rows = (run / "history.csv").read_text().splitlines()
    assert len(rows) == 3 and {"train_verts", "train_joints", "train_root", "val_mpjpe_rr_cm",
                               "val_mpvpe_cm"} <= set(rows[0].split(","))
    assert (run / "curves.png").stat().st_size > 1000
    ckpt = load_checkpoint(run / "best.pt", "manocnn")  # weights_only=True inside
    assert ckpt["config"]["task"]["supervision"] == "verts+joints" and ckpt["config"]["task"]["preset"] == "tiny"
    with pytest.raises(TrainingInterrupted):  # killed after step 3 of 6; last.pt holds step 2
        train(task, train_set, val_set, p.train, tmp_path / "killed", stop_after_steps=3, **quiet)
    early = _weights(tmp_path / "killed")
    resumed = train(task, train_set, val_set, p.train, tmp_path / "killed", **quiet)
    assert resumed.resumed_from == (0, 2)
    a, b = _weights(run), _weights(tmp_path / "killed")
    assert a.keys() == b.keys() and all(torch.equal(a[k], b[k]) for k in a)
    assert not all(torch.equal(a[k], early[k]) for k in a)  # training moved the weights: the check above can fail


def _cli(*args, env=None):
    env = {**os.environ, "PYTHONPATH": str(REPO), **(env or {})}
    return subprocess.run([sys.executable, "-m", "uvmodel", *args], capture_output=True, text=True, env=env, cwd=REPO)


def test_train_cli_then_predict_writes_a_valid_file(tmp_path):
    from graspeval.io.schema import read_hand_set

    run = tmp_path / "run"
    res = _cli("train", "manocnn", "--data", str(DEMO), "--out", str(run), "--preset", "tiny", "--epochs", "1")
    assert res.returncode == 0, res.stderr[-2000:]
    assert json.loads((run / "command.json").read_text())["kind"] == "manocnn"
    pred = tmp_path / "pred.npz"
    res = _cli("predict", "--checkpoint", str(run / "best.pt"), "--data", str(DEMO), "--out", str(pred))
    assert res.returncode == 0, res.stderr[-2000:]
    hs = read_hand_set(pred)  # graspeval's validation
    assert len(hs) == 105 and hs.hand_model == "openhand-right" and hs.hand_verts.shape == (105, 1646, 3)
    assert np.isfinite(hs.hand_verts).all() and hs.hand_joints is not None and hs.contact is None
    record = json.loads((tmp_path / "pred.json").read_text())
    assert record["method"] == "manocnn" and record["root"] == "object" and len(record["checkpoint_sha256"]) == 64
    res = _cli("predict", "--checkpoint", str(run / "best.pt"), "--data", str(DEMO), "--out", str(pred),
               "--save-maps", str(tmp_path / "maps.npz"))
    assert res.returncode == 2 and "predicts hand parameters, not UV maps" in res.stderr


def _write_mano(folder: Path) -> Path:
    spec = importlib.util.spec_from_file_location("dataset_fixtures", REPO / "tests/graspeval/dataset_fixtures.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module.write_mano(folder, sides=("right",))


def test_a_users_mano_is_trained_on_the_joints(tmp_path):
    mano = _write_mano(tmp_path / "mano")
    layer = hand_layer_for("openhand-right", mano_dir=mano)
    assert layer.name == "mano-right" and layer.n_verts == 778 and layer.n_shape == 10
    p, task, train_set, val_set = _setup(layer=layer)
    assert task.supervision == "joints" and task.config_record()["hand_model"] == "mano-right"
    summary = train(task, train_set, val_set, p.train, tmp_path / "run", progress=False, log=lambda m: None)
    header = (tmp_path / "run" / "history.csv").read_text().splitlines()[0].split(",")
    assert summary.steps_run == 6 and "train_joints" in header and "train_verts" not in header
    assert "val_mpvpe_cm" not in header
    from uvmodel.infer.predict_manocnn import load_manocnn, predict_manocnn_dataset

    model, layer2, _ = load_manocnn(tmp_path / "run" / "best.pt", mano_dir=mano)
    ids, _, _, verts, joints = predict_manocnn_dataset(model, layer2, val_set.dataset, "object", indices=[0, 1])
    assert len(ids) == 2 and verts.shape == (2, 778, 3) and joints.shape == (2, 21, 3) and np.isfinite(verts).all()
    with pytest.raises(ValueError, match="UVGRASP_MANO_DIR"):
        load_manocnn(tmp_path / "run" / "best.pt", mano_dir=tmp_path / "nowhere")


def test_cli_user_mistakes_exit_2_without_traceback(tmp_path):
    cases = [
        (["train", "manocnn", "--data", str(tmp_path), "--out", str(tmp_path / "r")], "is not a dataset folder"),
        (["train", "manocnn", "--data", str(DEMO), "--out", str(tmp_path / "r"), "--preset", "huge"],
         "--preset: expected one of paper, cpu, tiny"),
        (["train", "manocnn", "--data", str(DEMO), "--out", str(tmp_path / "r"), "--hand-model", "robot"],
         "--hand-model: expected one of"),
        (["train", "manocnn", "--data", str(DEMO), "--out", str(tmp_path / "r"), "--mano-dir", "/no/such"],
         "--mano-dir: '/no/such' is not a folder"),
        (["train", "manocnn", "--data", str(DEMO), "--out", str(tmp_path / "r"), "--mano-dir", str(tmp_path)],
         "MANO"),
    ]
    for args, message in cases:
        res = _cli(*args)
        assert res.returncode == 2 and message in res.stderr and "Traceback" not in res.stderr, (args, res.stderr)
