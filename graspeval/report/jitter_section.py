"""Report blocks for SD's own noise (``--sd-jitter K``): a run's section and compare's verdict."""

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
    head: list[Block] = [Heading("SD noise under sub-millimetre translation"),
                         Paragraph(f"Each sample was simulated {doc['k']} more times with the whole scene (hand and "
                                   f"object) translated by offsets of at most {1000 * doc['max_offset_m']:.2f} mm per "
                                   "axis, drawn from the run's seed. Physics is translation-invariant, so the spread "
                                   "is the simulation's own noise (floating point and contact generation), not a "
                                   "property of the grasp.")]
    if not doc["n"]:
        return head + [Paragraph("No sample has a successful protocol run and re-run, so there is no spread.")]
    ci = doc["mean_sd_ci95_cm"]
    rows = (("samples with re-runs", str(doc["n"])),
            ("verdict flips (stable/unstable changes between runs)", f"{doc['n_flips']} ({doc['flip_rate']:.1%})"),
            ("mean SD, protocol runs", f"{doc['mean_sd_cm']:.3f} cm"),
            ("95 % noise interval of mean SD", f"[{ci[0]:.3f}, {ci[1]:.3f}] cm (± {1.96 * doc['mean_sd_noise_cm']:.3f})"),
            ("median per-sample standard deviation", f"{doc['median_std_cm']:.4f} cm"),
            ("largest per-sample range", f"{doc['max_range_cm']:.3f} cm"),
            ("mean SD per offset (protocol first)", ", ".join(fmt_value(v, ".3f") for v in doc["replicate_mean_sd_cm"])
             if doc.get("replicate_mean_sd_cm") else "-"))
    blocks = head + [Table(("statistic", "value"), rows, "sd-jitter",
                           "noise interval: normal approximation from the per-sample standard deviations "
                           "(sqrt(sum s_i^2) / n); it is not the data set's sampling interval")]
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
                  "noise limit: 1.96 sqrt(noise_a^2 + noise_b^2) from both runs' --sd-jitter re-runs; a difference "
                  "within it could come from discretisation alone")]
