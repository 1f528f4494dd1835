"""Replicated SD: the scene re-simulated under sub-millimetre translations (``--sd-replicates K``).

Physics is translation-invariant, so any change of SD when the whole scene (hand and object together)
moves by a fraction of a millimetre is the discretisation's noise: float rounding of positions, contact
generation, the order of solver constraints. Per-sample SD is not a function of the scene beyond the last
bit of its float64 input (reports/benchmarks.md, "SD chaos under float-level perturbation"), so with K > 0
a sample's ``sd_cm`` is the mean over its unperturbed run and the K translated re-runs, its spread is
recorded, and the run states the noise of its mean (``sd_noise_cm``). K = 0 is the published protocol's
single run. Pure functions; the simulator hook runs the extra simulations.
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
    "noise_half_width",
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
    """A sample's replicated SD from its unperturbed run and its K translated re-runs.

    Args:
        sd_cm: the unperturbed (protocol) run's SD of the sample, cm. jitter_cm: K SDs of the translated
            scenes, cm (None where a re-run failed; such a re-run counts in none of the statistics).
        threshold_cm: stable when SD < this.

    Returns:
        sd_cm (the mean over the runs that succeeded), sd_single_cm (the unperturbed run), sd_jitter_cm
        (the K values), sd_jitter_std_cm (sample standard deviation, ddof 1, over the runs),
        sd_jitter_range_cm (max - min), sd_verdict_flips (whether the stable/unstable verdict differs
        between any two runs), sd_stable_prob (share of the runs below ``threshold_cm``); the spread
        statistics are None with no successful re-run.
    """
    values = [float(sd_cm)] + [float(v) for v in jitter_cm if v is not None]
    arr = np.array(values)
    stable = arr < threshold_cm
    out: dict[str, Any] = {"sd_cm": float(arr.mean()), "sd_single_cm": float(sd_cm),
                           "sd_jitter_cm": [None if v is None else float(v) for v in jitter_cm],
                           "sd_jitter_std_cm": None, "sd_jitter_range_cm": None, "sd_verdict_flips": None,
                           "sd_stable_prob": float(stable.mean())}
    if len(values) < 2:
        return out
    out.update(sd_jitter_std_cm=float(arr.std(ddof=1)), sd_jitter_range_cm=float(arr.max() - arr.min()),
               sd_verdict_flips=bool(stable.any() and not stable.all()))
    return out


def noise_half_width(stds_cm: np.ndarray, k: int) -> float:
    """Half-width (cm) of the 95 % interval of a set's mean replicated SD due to the simulation's noise alone.

    stds_cm: (N,) per-sample standard deviations of single runs (over each sample's K + 1 runs). Each
    sample's mean over K + 1 runs has standard error s_i / sqrt(K + 1); samples are independent, so the
    set mean's is sqrt(sum_i s_i^2 / (K + 1)) / N (normal approximation).
    """
    stds = np.asarray(stds_cm, dtype=np.float64)
    return float(_Z95 * np.sqrt((stds ** 2).sum() / (k + 1)) / stds.size)


def run_jitter_summary(ok_metrics: Sequence[Mapping[str, Any]], k: int,
                       max_offset_m: float) -> dict[str, Any] | None:
    """Per-run replicate statistics for metrics.json ``sd_jitter``, or None when the run had no replicates.

    ``flip_rate``: share of replicated samples whose verdict flips. ``mean_sd_cm``: mean replicated SD.
    ``mean_sd_noise_cm``: standard error of the mean of single runs due to the simulation's noise alone,
    sqrt(sum_i s_i^2) / n with s_i the per-sample standard deviation; ``sd_noise_cm``: the 95 % half-width
    of the replicated mean's (``noise_half_width``), ``mean_sd_ci95_cm`` the interval it gives.
    ``replicate_mean_sd_cm``: mean SD over the same samples for the unperturbed run and each offset.
    The sampling uncertainty over the data set is another matter (compare's paired bootstrap).
    """
    if k <= 0:
        return None
    rows = [m for m in ok_metrics if m.get("sd_cm") is not None and m.get("sd_jitter_std_cm") is not None]
    doc: dict[str, Any] = {"k": int(k), "max_offset_m": float(max_offset_m), "n": len(rows), "flip_rate": None,
                           "n_flips": 0, "mean_sd_cm": None, "mean_sd_noise_cm": None, "sd_noise_cm": None,
                           "mean_sd_ci95_cm": None, "median_std_cm": None, "max_range_cm": None,
                           "replicate_mean_sd_cm": None}
    if not rows:
        return doc
    sd = np.array([m["sd_cm"] for m in rows], dtype=np.float64)
    std = np.array([m["sd_jitter_std_cm"] for m in rows], dtype=np.float64)
    flips = sum(bool(m.get("sd_verdict_flips")) for m in rows)
    half = noise_half_width(std, k)
    mean = float(sd.mean())
    replicates = None
    if all(len(m.get("sd_jitter_cm") or []) == k and None not in m["sd_jitter_cm"] for m in rows):
        table = np.array([m["sd_jitter_cm"] for m in rows], dtype=np.float64)
        single = float(np.mean([m.get("sd_single_cm", m["sd_cm"]) for m in rows]))
        replicates = [single] + [float(x) for x in table.mean(axis=0)]
    doc.update(flip_rate=flips / len(rows), n_flips=int(flips), mean_sd_cm=mean,
               mean_sd_noise_cm=float(np.sqrt((std ** 2).sum()) / len(rows)), sd_noise_cm=half,
               mean_sd_ci95_cm=[mean - half, mean + half], median_std_cm=float(np.median(std)),
               max_range_cm=float(max(m["sd_jitter_range_cm"] for m in rows)), replicate_mean_sd_cm=replicates)
    return doc


def jitter_comparison(base: Mapping[str, Any] | None, run: Mapping[str, Any] | None,
                      diff_cm: float | None) -> dict[str, Any] | None:
    """Whether two runs' mean SD difference is within their simulation noise, or None without replicates in both.

    limit_cm: sqrt(half_a^2 + half_b^2) of the two runs' ``sd_noise_cm`` (95 % half-widths of their means
    due to the simulation alone); within_noise: |diff| <= limit_cm.
    """
    if not base or not run or diff_cm is None:
        return None
    a, b = base.get("sd_noise_cm"), run.get("sd_noise_cm")
    if a is None or b is None:
        return None
    limit = float(math.hypot(a, b))
    return {"diff_cm": float(diff_cm), "noise_cm": limit / _Z95, "limit_cm": limit,
            "within_noise": bool(abs(diff_cm) <= limit)}
