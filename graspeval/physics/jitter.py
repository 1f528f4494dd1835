"""SD's own noise: the scene re-simulated under sub-millimetre translations (``--sd-jitter K``).

Physics is translation-invariant, so any change of SD when the whole scene (hand and object together)
moves by a fraction of a millimetre is the discretisation's noise: float rounding of positions, contact
generation, the order of solver constraints. Pure functions; the simulator hook runs the extra simulations.
"""

from __future__ import annotations

import math
from typing import Any, Mapping, Sequence

import numpy as np

__all__ = [
    "JITTER_MAX_OFFSET_M",
    "jitter_offsets",
    "translate_scene",
    "sample_jitter",
    "run_jitter_summary",
    "jitter_comparison",
]

JITTER_MAX_OFFSET_M = 0.0005  # each axis of an offset uniform in [-0.5, 0.5] mm: |offset| <= 0.87 mm
_Z95 = 1.959963984540054  # two-sided 95 % normal quantile


def jitter_offsets(k: int, seed: int, max_offset_m: float = JITTER_MAX_OFFSET_M) -> np.ndarray:
    """(K, 3) float64 scene translations in metres, each axis uniform in [-max_offset_m, max_offset_m].

    The same K offsets serve every sample of a run, so a sample's jitter does not depend on the order in
    which workers take samples; they come from ``seed`` alone.
    """
    if k < 0:
        raise ValueError(f"sd_jitter: expected K >= 0 extra simulations, got {k}")
    if not (math.isfinite(max_offset_m) and 0.0 < max_offset_m < 0.001):
        raise ValueError(f"jitter max offset: expected a value in (0, 0.001) m (sub-millimetre), got {max_offset_m}")
    return np.random.default_rng(seed).uniform(-max_offset_m, max_offset_m, size=(k, 3))


def translate_scene(hand_verts: np.ndarray, object_pose: np.ndarray,
                    offset: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The whole scene moved by ``offset``: hand_verts (V, 3) and object_pose (4, 4), metres, camera frame."""
    offset = np.asarray(offset, dtype=np.float64)
    pose = np.array(object_pose, dtype=np.float64)
    pose[:3, 3] += offset
    return np.asarray(hand_verts, dtype=np.float64) + offset, pose


def sample_jitter(sd_cm: float, jitter_cm: Sequence[float | None], threshold_cm: float) -> dict[str, Any]:
    """Per-sample noise of SD from the protocol run and its K translated re-runs.

    Args:
        sd_cm: the protocol's SD of the sample, cm. jitter_cm: K SDs of the translated scenes, cm
            (None where a re-run failed; such a re-run counts in none of the statistics).
        threshold_cm: stable when SD < this.

    Returns:
        sd_jitter_cm (the K values), sd_jitter_std_cm (sample standard deviation, ddof 1, over the
        protocol run and the re-runs), sd_jitter_range_cm (max - min), sd_verdict_flips (whether the
        stable/unstable verdict differs between any two of them); the statistics are None with no re-run.
    """
    values = [float(sd_cm)] + [float(v) for v in jitter_cm if v is not None]
    out: dict[str, Any] = {"sd_jitter_cm": [None if v is None else float(v) for v in jitter_cm],
                           "sd_jitter_std_cm": None, "sd_jitter_range_cm": None, "sd_verdict_flips": None}
    if len(values) < 2:
        return out
    arr = np.array(values)
    stable = arr < threshold_cm
    out.update(sd_jitter_std_cm=float(arr.std(ddof=1)), sd_jitter_range_cm=float(arr.max() - arr.min()),
               sd_verdict_flips=bool(stable.any() and not stable.all()))
    return out


def run_jitter_summary(ok_metrics: Sequence[Mapping[str, Any]], k: int,
                       max_offset_m: float) -> dict[str, Any] | None:
    """Per-run jitter statistics for metrics.json ``sd_jitter``, or None when the run was not jittered.

    ``flip_rate``: share of jittered samples whose verdict flips. ``mean_sd_noise_cm``: standard error of
    mean SD due to the simulation's noise alone, sqrt(sum_i s_i^2) / n with s_i the per-sample standard
    deviation; ``mean_sd_ci95_cm``: mean SD of the protocol runs +- 1.96 of it (normal approximation).
    ``replicate_mean_sd_cm``: mean SD over the same samples for the protocol run and each offset.
    The sampling uncertainty over the data set is another matter (compare's paired bootstrap).
    """
    if k <= 0:
        return None
    rows = [m for m in ok_metrics if m.get("sd_cm") is not None and m.get("sd_jitter_std_cm") is not None]
    doc: dict[str, Any] = {"k": int(k), "max_offset_m": float(max_offset_m), "n": len(rows), "flip_rate": None,
                           "n_flips": 0, "mean_sd_cm": None, "mean_sd_noise_cm": None, "mean_sd_ci95_cm": None,
                           "median_std_cm": None, "max_range_cm": None, "replicate_mean_sd_cm": None}
    if not rows:
        return doc
    sd = np.array([m["sd_cm"] for m in rows], dtype=np.float64)
    std = np.array([m["sd_jitter_std_cm"] for m in rows], dtype=np.float64)
    flips = sum(bool(m.get("sd_verdict_flips")) for m in rows)
    noise = float(np.sqrt((std ** 2).sum()) / len(rows))
    mean = float(sd.mean())
    replicates = None
    if all(len(m.get("sd_jitter_cm") or []) == k and None not in m["sd_jitter_cm"] for m in rows):
        table = np.array([m["sd_jitter_cm"] for m in rows], dtype=np.float64)
        replicates = [mean] + [float(x) for x in table.mean(axis=0)]
    doc.update(flip_rate=flips / len(rows), n_flips=int(flips), mean_sd_cm=mean, mean_sd_noise_cm=noise,
               mean_sd_ci95_cm=[mean - _Z95 * noise, mean + _Z95 * noise], median_std_cm=float(np.median(std)),
               max_range_cm=float(max(m["sd_jitter_range_cm"] for m in rows)), replicate_mean_sd_cm=replicates)
    return doc


def jitter_comparison(base: Mapping[str, Any] | None, run: Mapping[str, Any] | None,
                      diff_cm: float | None) -> dict[str, Any] | None:
    """Whether two runs' mean SD difference is within their simulation noise, or None without jitter in both.

    noise_cm: sqrt(noise_a^2 + noise_b^2), the standard error of the difference from the simulation's
    noise alone; within_noise: |diff| <= 1.96 noise_cm.
    """
    if not base or not run or diff_cm is None:
        return None
    a, b = base.get("mean_sd_noise_cm"), run.get("mean_sd_noise_cm")
    if a is None or b is None:
        return None
    noise = float(math.hypot(a, b))
    return {"diff_cm": float(diff_cm), "noise_cm": noise, "limit_cm": _Z95 * noise,
            "within_noise": bool(abs(diff_cm) <= _Z95 * noise)}
