"""Noisy predictions made from a synthetic dataset's ground truth (the demo split's three noise levels)."""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch

from graspeval.io.schema import write_hand_set
from uvmodel.data.synth import HAND_MODEL
from uvmodel.hand import HandLayer

__all__ = ["NoiseLevel", "NOISE_LEVELS", "noisy_hands", "write_noisy_predictions"]


@dataclass(frozen=True)
class NoiseLevel:
    """How a prediction departs from the ground truth, applied through the hand layer."""

    name: str
    joint_std_rad: float  # std of Gaussian noise on every finger joint's axis-angle component, radians
    transl_m: float  # length of a translation offset in a random direction, metres
    scale: float  # shrink (< 1) or swell (> 1) of the hand about its wrist joint


NOISE_LEVELS = (
    NoiseLevel("small", 0.05, 0.003, 0.98),
    NoiseLevel("medium", 0.15, 0.010, 1.05),
    NoiseLevel("large", 0.30, 0.020, 0.90),
)


def noisy_hands(axis_angle: np.ndarray, betas: np.ndarray, transl: np.ndarray, level: NoiseLevel,
                rng: np.random.Generator, layer) -> tuple[np.ndarray, np.ndarray]:
    """Perturbed hands.

    Args:
        axis_angle: (N, 16, 3) radians (camera frame, row 0 global); betas: (N, S); transl: (N, 3) metres.
        level: the noise; rng: its generator; layer: the ``HandLayer``.

    Returns:
        verts (N, V, 3) and joints (N, 21, 3) float32 metres, camera frame.
    """
    noisy = axis_angle.astype(np.float64).copy()
    noisy[:, 1:] += rng.normal(0.0, level.joint_std_rad, size=noisy[:, 1:].shape)
    direction = rng.normal(size=transl.shape)
    direction /= np.linalg.norm(direction, axis=1, keepdims=True)
    with torch.no_grad():
        out = layer(torch.as_tensor(noisy, dtype=layer.dtype), torch.as_tensor(betas, dtype=layer.dtype),
                    torch.as_tensor(transl, dtype=layer.dtype))
    verts, joints = out.verts.double().numpy(), out.joints.double().numpy()
    wrist = joints[:, :1]
    shift = (level.transl_m * direction)[:, None]
    verts = (verts - wrist) * level.scale + wrist + shift
    joints = (joints - wrist) * level.scale + wrist + shift
    return verts.astype(np.float32), joints.astype(np.float32)


def write_noisy_predictions(dataset: Path, out: Path, level: NoiseLevel, seed: int) -> Path:
    """A schema v1 prediction file for every sample of a `uvmodel synth` dataset.

    The noise comes from ``np.random.default_rng([seed, level index])``: deterministic.
    Contact is predicted as the ground truth's (a perfect contact head) only for the small level;
    the others leave it out.
    """
    dataset = Path(dataset)
    index = json.loads((dataset / "index.json").read_text())
    labels = []
    for record in index["samples"]:
        with np.load(dataset / record["labels"], allow_pickle=False) as data:
            labels.append({k: data[k] for k in data.files})
    stack = lambda key: np.stack([x[key] for x in labels])  # noqa: E731
    rng = np.random.default_rng([seed, [lv.name for lv in NOISE_LEVELS].index(level.name)])
    verts, joints = noisy_hands(stack("hand_axis_angle"), stack("hand_betas"), stack("hand_transl"), level, rng,
                                HandLayer(HAND_MODEL))
    return write_hand_set(out, sample_id=[r["id"] for r in index["samples"]], hand_verts=verts,
                          hand_model=HAND_MODEL, object_id=[str(x["object_id"]) for x in labels],
                          object_pose=stack("object_pose"), hand_joints=joints,
                          contact=stack("contact") if level.name == "small" else None)
