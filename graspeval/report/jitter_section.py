"""Report blocks for replicated SD (``--sd-replicates K``): a run's noise section and compare's verdict."""

from __future__ import annotations

from typing import Any, Mapping

from graspeval.report.markdown import Block, Heading, Paragraph, Table, fmt_value
from graspeval.report.rundir import RunData

__all__ = ["compare_jitter_blocks", "jitter_blocks"]

_SHOWN_FLIPS = 10


def jitter_blocks(run: RunData) -> list[Block]:
    """The "SD noise" section of a run's report; nothing when the run was not jittered."""
    doc = run.metrics.get("sd_jitter")
    if not doc:
        return []
    head: list[Block] = [Heading("Replicated SD and its simulation noise"),
                         Paragraph(f"Each sample was simulated {doc['k']} more times with the whole scene (hand and "
                                   f"object) translated by offsets of at most {1000 * doc['max_offset_m']:.2f} mm per "
                                   "axis, drawn from the run's seed (--sd-replicates). Physics is "
                                   "translation-invariant, so the spread is the simulation's own noise (floating point "
                                   "and contact generation), not a property of the grasp; the SD of this run is each "
                                   "sample's mean over its runs, and its stable verdict a probability.")]
    if not doc["n"]:
        return head + [Paragraph("No sample has a successful protocol run and re-run, so there is no spread.")]
    ci = doc["mean_sd_ci95_cm"]
    half = doc.get("sd_noise_cm")
    single = run.metrics.get("sd_single_cm")
    prob = run.metrics.get("sd_stable_prob")
    rows = (("samples with re-runs", str(doc["n"])),
            ("verdict flips (stable/unstable changes between runs)", f"{doc['n_flips']} ({doc['flip_rate']:.1%})"),
            ("mean SD, replicated (each sample's mean over its runs)", f"{doc['mean_sd_cm']:.3f} cm"),
            ("95 % simulation-noise interval of that mean", f"[{ci[0]:.3f}, {ci[1]:.3f}] cm"
             + ("" if half is None else f" (± {half:.3f})")),
            ("mean SD, unperturbed runs only (the published protocol's single run)",
             "-" if single is None else f"{single:.3f} cm"),
            ("mean probability of the stable verdict", "-" if prob is None else f"{prob:.3f}"),
            ("median per-sample standard deviation", f"{doc['median_std_cm']:.4f} cm"),
            ("largest per-sample range", f"{doc['max_range_cm']:.3f} cm"),
            ("mean SD per offset (unperturbed first)", ", ".join(fmt_value(v, ".3f") for v in doc["replicate_mean_sd_cm"])
             if doc.get("replicate_mean_sd_cm") else "-"))
    blocks = head + [Table(("statistic", "value"), rows, "sd-jitter",
                           "noise interval: 1.96 sqrt(sum_i s_i^2 / (K + 1)) / n from the per-sample standard "
                           "deviations s_i (normal approximation); it is not the data set's sampling interval")]
    flips = [r for r in run.rows if r.get("sd_verdict_flips") == "True"]
    flips.sort(key=lambda r: (-float(r["sd_jitter_range_cm"]), r["sample_id"]))
    if flips:
        shown = ", ".join(f"{r['sample_id']} (SD {float(r['sd_cm']):.2f} cm, range {float(r['sd_jitter_range_cm']):.2f})"
                          for r in flips[:_SHOWN_FLIPS])
        more = f" and {len(flips) - _SHOWN_FLIPS} more" if len(flips) > _SHOWN_FLIPS else ""
        blocks.append(Paragraph(f"Samples whose verdict flips, largest range first: {shown}{more}.", note=True))
    return blocks


def compare_jitter_blocks(result: Mapping[str, Any]) -> list[Block]:
    """Compare's paragraph on whether each run's SD difference is within the simulation's noise."""
    entries = {name: v for name, v in (result.get("sd_jitter") or {}).items() if v}
    if not entries:
        return []
    rows = tuple((name, f"{v['diff_cm']:+.3f}", f"{v['limit_cm']:.3f}",
                  "within the simulation's noise" if v["within_noise"] else "beyond the simulation's noise")
                 for name, v in entries.items())
    return [Heading("SD difference against the simulation's noise"),
            Table(("run", "mean SD difference (cm)", "noise limit (cm)", "verdict"), rows, "sd-jitter-compare",
                  "noise limit: sqrt(a^2 + b^2) of both runs' sd_noise_cm (--sd-replicates); a difference within it "
                  "could come from the simulation's noise alone")]
