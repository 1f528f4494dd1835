"""Structured noise for the VAEs' training inputs: the true hand moved the way RGB2UV errs, measured on a
validation split.

GraspVAE and Hand Only learn to map RGB2UV's coordinate map onto the truth. Trained on RGB2UV's maps of its
own training images, they see errors much smaller than at test time; trained on the truth plus per-texel
noise, they learn to smooth texels, which is not the error RGB2UV makes. ``PoseNoise`` moves the hand
instead, in the terms of its kinematic chain (issue 23: "per-joint rotation and translation noise"):

- articulation: each of the 15 finger joints' local rotation is composed with a random rotation (axis-angle,
  each component N(0, ``articulation_rad``^2));
- global rotation: the whole hand turns about the centroid of its 21 joints (axis-angle, each component
  N(0, ``global_rad``^2));
- scale: the hand is scaled about that centroid by exp(N(0, ``log_scale``^2));
- translation: the centroid moves by N(0, ``translation_m[i]``^2) along camera x, y and z.

About the centroid, not the wrist: RGB2UV sees the whole hand, and its absolute MPJPE is lower than its
root-relative one (1.84 against 2.18 cm for the committed file on the bank's validation split), so its
errors of placement are smallest near the middle of the hand; noise about the wrist gave a noised truth
with 3.0 cm MPJPE at RGB2UV's root-relative and PA errors.

``calibrate_pose_noise`` measures the four from RGB2UV's predictions of a validation split, so that the noised
truth has RGB2UV's mean errors (RGB2UV's errors are heavy-tailed: root-mean-square statistics, tried first,
gave a noised truth with twice its MPJPE):

- articulation: by bisection, the value whose noised truth has RGB2UV's PA-MPJPE (the similarity alignment
  removes the other three terms, so this one alone sets it); one value for all finger joints (no per-joint fit);
- translation: per camera axis, sqrt(pi / 2) times the mean absolute error of the joints' centroid (a
  normal's mean deviation);
- global rotation and scale: their ratio from robust statistics of the similarity (Procrustes) transform of
  the centred joints (median angle / 1.538, the median of a 3-D normal vector's length, and median
  |log scale| / 0.674), then one factor on both, by bisection, so that the noised truth has RGB2UV's
  root-relative MPJPE (with the articulation above).

The absolute MPJPE of the noised truth is not fitted: the report gives it beside RGB2UV's, as a check.
"""

from __future__ import annotations

import json
import math
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np
import torch

from graspeval.geometry.alignment import procrustes_transform
from graspeval.metrics import mpjpe
from uvmodel.hand.lbs import batch_rodrigues

__all__ = ["POSE_NOISE_SCHEMA", "PoseNoise", "calibrate_pose_noise", "load_pose_noise", "perturb_hands"]

POSE_NOISE_SCHEMA = "uvmodel.pose_noise/1"


@dataclass(frozen=True)
class PoseNoise:
    """Standard deviations of the structured noise (module docstring); radians, log units, metres."""

    articulation_rad: float
    global_rad: float
    log_scale: float
    translation_m: tuple[float, float, float]

    def __post_init__(self) -> None:
        values = (self.articulation_rad, self.global_rad, self.log_scale, *self.translation_m)
        if len(self.translation_m) != 3 or not all(math.isfinite(v) and v >= 0 for v in values):
            raise ValueError(f"PoseNoise: expected finite standard deviations >= 0 and 3 translation axes, got {self}")

    def as_dict(self) -> dict:
        """The JSON form (what ``load_pose_noise`` reads back and a run's config records)."""
        return {**asdict(self), "translation_m": list(self.translation_m)}


def load_pose_noise(path: str | Path) -> tuple[PoseNoise, dict]:
    """(noise, the whole record) from a file written by ``uvmodel train pose-noise``. Raises ValueError naming
    the file and key when it is not one."""
    path = Path(path)
    try:
        record = json.loads(path.read_text())
    except (OSError, json.JSONDecodeError) as exc:
        raise ValueError(f"{path}: not a readable pose-noise file ({exc})") from None
    if not isinstance(record, dict) or record.get("schema") != POSE_NOISE_SCHEMA:
        got = record.get("schema") if isinstance(record, dict) else type(record).__name__
        raise ValueError(f"{path}: schema: expected {POSE_NOISE_SCHEMA!r}, got {got!r}")
    try:
        n = record["noise"]
        noise = PoseNoise(float(n["articulation_rad"]), float(n["global_rad"]), float(n["log_scale"]),
                          tuple(float(t) for t in n["translation_m"]))
    except (KeyError, TypeError, ValueError) as exc:
        raise ValueError(f"{path}: noise: expected articulation_rad, global_rad, log_scale and translation_m "
                         f"({exc})") from None
    return noise, record


def _draws(n: int, rng: np.random.Generator) -> dict[str, np.ndarray]:
    """Standard normal draws of one batch of ``n`` hands (scaled by a PoseNoise later, so a calibration can
    reuse them: common random numbers)."""
    return {"art": rng.standard_normal((n, 15, 3)), "glob": rng.standard_normal((n, 3)),
            "scale": rng.standard_normal(n), "trans": rng.standard_normal((n, 3))}


def _apply(layer, axis_angle, betas, transl, noise: PoseNoise, draws) -> tuple[torch.Tensor, torch.Tensor]:
    dt = layer.dtype
    aa = torch.as_tensor(np.asarray(axis_angle), dtype=dt)
    n = aa.shape[0]
    R = batch_rodrigues(aa.reshape(-1, 3)).reshape(n, 16, 3, 3)
    art = batch_rodrigues(torch.as_tensor(draws["art"] * noise.articulation_rad, dtype=dt).reshape(-1, 3))
    glob = batch_rodrigues(torch.as_tensor(draws["glob"] * noise.global_rad, dtype=dt))
    R = torch.cat([R[:, :1], R[:, 1:] @ art.reshape(n, 15, 3, 3)], dim=1)
    out = layer.forward_rotmat(R, torch.as_tensor(np.asarray(betas), dtype=dt),
                               torch.as_tensor(np.asarray(transl), dtype=dt))
    centre = out.joints.mean(dim=1, keepdim=True)
    s = torch.exp(torch.as_tensor(draws["scale"] * noise.log_scale, dtype=dt))[:, None, None]
    t = torch.as_tensor(draws["trans"] * np.asarray(noise.translation_m), dtype=dt)[:, None]

    def move(x: torch.Tensor) -> torch.Tensor:
        return centre + s * (x - centre) @ glob.transpose(1, 2) + t

    return move(out.verts), move(out.joints)


def perturb_hands(layer, axis_angle, betas, transl, noise: PoseNoise,
                  rng: np.random.Generator) -> tuple[torch.Tensor, torch.Tensor]:
    """The hands of the given parameters, moved by ``noise``.

    Args:
        layer: a ``uvmodel.hand.layer.HandLayer`` (its dtype is the result's).
        axis_angle: (N, 16, 3) radians; betas: (N, S); transl: (N, 3) metres, camera frame (a sample's labels).
        noise: the standard deviations. rng: the generator of the draws.

    Returns:
        verts (N, V, 3), joints (N, 21, 3), metres, camera frame.
    """
    return _apply(layer, axis_angle, betas, transl, noise, _draws(len(axis_angle), rng))


def _errors_cm(pred_joints: np.ndarray, gt_joints: np.ndarray) -> dict[str, float]:
    """Mean MPJPE, root-relative and PA-MPJPE in cm (graspeval's metric)."""
    return {key: 100 * float(mpjpe(pred_joints, gt_joints, alignment).mean())
            for key, alignment in (("mpjpe_cm", "none"), ("rr_mpjpe_cm", "root"), ("pa_mpjpe_cm", "procrustes"))}


def calibrate_pose_noise(layer, pred_joints: np.ndarray, gt_joints: np.ndarray, axis_angle: np.ndarray,
                         betas: np.ndarray, transl: np.ndarray, seed: int = 0,
                         iterations: int = 30) -> tuple[PoseNoise, dict]:
    """Measure ``PoseNoise`` from predictions of a validation split (module docstring).

    Args:
        layer: the hand layer of the labels (float64 advised).
        pred_joints, gt_joints: (N, 21, 3) metres, camera frame, predicted and true joints of the same samples.
        axis_angle, betas, transl: (N, 16, 3), (N, S), (N, 3): the true hands' parameters (labels).
        seed: of the draws of the articulation search. iterations: bisection steps.

    Returns:
        (noise, report): report holds the prediction's errors, the noised truth's errors with the measured
        noise (same draws), and the raw statistics.
    """
    pred = np.asarray(pred_joints, np.float64)
    gt = np.asarray(gt_joints, np.float64)
    if pred.shape != gt.shape or pred.ndim != 3 or pred.shape[1:] != (21, 3):
        raise ValueError(f"pred_joints / gt_joints: expected two (N, 21, 3) arrays, got {pred.shape} and {gt.shape}")
    if len(pred) < 2:
        raise ValueError(f"pred_joints: expected at least 2 samples, got {len(pred)}")
    centre_error = pred.mean(axis=1) - gt.mean(axis=1)
    trans = np.sqrt(np.pi / 2) * np.mean(np.abs(centre_error), axis=0)
    scale, rot, _ = procrustes_transform(pred, gt)  # it centres both sets itself
    angle = np.arccos(np.clip((np.trace(rot, axis1=1, axis2=2) - 1) / 2, -1.0, 1.0))
    angle_median, log_scale_median = float(np.median(angle)), float(np.median(np.abs(np.log(scale))))
    glob0, log_scale0 = angle_median / 1.5382, log_scale_median / 0.6745
    target = _errors_cm(pred, gt)
    draws = _draws(len(pred), np.random.default_rng(seed))

    def errors(noise: PoseNoise) -> dict[str, float]:
        _, joints = _apply(layer, axis_angle, betas, transl, noise, draws)
        return _errors_cm(joints.detach().cpu().numpy().astype(np.float64), gt)

    def search(stat: str, make, hi: float) -> float:
        """The value x of the noise ``make(x)`` whose noised truth has the prediction's ``stat`` (bisection;
        the error grows with x under common random numbers)."""
        lo, goal = 0.0, target[stat]
        while errors(make(hi))[stat] < goal and hi < 64.0:
            lo, hi = hi, 2 * hi
        for _ in range(iterations):
            mid = 0.5 * (lo + hi)
            lo, hi = (mid, hi) if errors(make(mid))[stat] < goal else (lo, mid)
        return 0.5 * (lo + hi)

    art = search("pa_mpjpe_cm", lambda x: PoseNoise(x, 0.0, 0.0, (0.0, 0.0, 0.0)), 0.25)
    k = search("rr_mpjpe_cm", lambda x: PoseNoise(art, x * glob0, x * log_scale0, (0.0, 0.0, 0.0)), 1.0)
    noise = PoseNoise(art, k * glob0, k * log_scale0, tuple(float(t) for t in trans))
    _, noised = _apply(layer, axis_angle, betas, transl, noise, draws)
    report = {"prediction": target, "noised_truth": _errors_cm(noised.detach().cpu().numpy().astype(np.float64), gt),
              "samples": int(len(pred)), "seed": int(seed),
              "statistics": {"centroid_mean_abs_error_m": [float(t) for t in np.mean(np.abs(centre_error), axis=0)],
                             "procrustes_angle_median_rad": angle_median,
                             "procrustes_log_scale_median_abs": log_scale_median,
                             "rotation_scale_factor": float(k)}}
    return noise, report


def pose_noise_record(noise: PoseNoise, report: dict, source: dict) -> dict:
    """The JSON record of a calibration (``load_pose_noise`` reads it back)."""
    return {"schema": POSE_NOISE_SCHEMA, "noise": noise.as_dict(), "report": report, "source": source}
