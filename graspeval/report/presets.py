"""Report presets: which metrics a run's report leads with, so it reads like the leaderboard it is compared with."""

from __future__ import annotations

from dataclasses import dataclass

__all__ = ["PRESETS", "Preset", "resolve_preset"]


@dataclass(frozen=True)
class Preset:
    """A named headline: metrics.json keys in the order the benchmark's own table gives them."""

    name: str
    headline: tuple[str, ...]
    description: str


# One place for every preset (see STYLE.md, timm's named configurations).
PRESETS: dict[str, Preset] = {p.name: p for p in (
    Preset("default", ("mpjpe_cm", "mpvpe_cm", "pd_mm", "siv_cm3", "sd_cm", "contact_ratio", "contact_iou", "f5",
                       "f15", "auc"),
           "the paper's table (MPJPE/MPVPE cm, PD mm, SIV cm^3, SD cm), then contact and accuracy scores"),
    Preset("freihand", ("pa_mpjpe_cm", "pa_mpvpe_cm", "f5", "f15", "auc", "mpjpe_cm", "mpvpe_cm", "f5_unaligned",
                        "f15_unaligned", "auc_unaligned"),
           "FreiHAND's eval.py: Procrustes-aligned (align_w_scale) joint and mesh errors, F@5/F@15 and AUC, "
           "then the unaligned ones"),
    Preset("ho3d", ("pa_mpjpe_cm", "pa_mpvpe_cm", "f5", "f15", "auc", "st_mpjpe_cm", "auc_st", "mpjpe_cm", "mpvpe_cm",
                    "f5_unaligned", "f15_unaligned", "auc_unaligned"),
           "HO3D's eval.py: Procrustes-aligned errors, F-scores and AUC, the scale-translation (align_sc_tr) "
           "joint error and AUC, then the unaligned ones"),
    Preset("dexycb", ("mpjpe_cm", "auc_unaligned", "rr_mpjpe_cm", "auc_rr", "pa_mpjpe_cm", "auc"),
           "dex-ycb-toolkit's hpe_eval.py: MPJPE and AUC absolute, root-relative and Procrustes-aligned "
           "(the toolkit prints mm; here cm)"),
)}


def resolve_preset(name: str | None) -> Preset:
    """The preset called ``name`` (None: ``default``); ValueError naming the known ones."""
    key = "default" if name is None else name
    if key not in PRESETS:
        raise ValueError(f"--preset: expected one of {', '.join(PRESETS)}, got {name!r}")
    return PRESETS[key]
