"""Which protocol each SD of a run comes from, and whether it can be set beside published SD numbers.

Published SD (ObMan, GraspTTA and the methods that copy their tables) comes from obman_train's
``run_simulation``: V-HACD on every posed object, a concave hand mesh, pybullet with fixed settings. Only
the ``obman-exact`` protocol with those settings reproduces it (bit for bit: reports/benchmarks.md, "SD
default vs obman-exact"). The default ``obman`` protocol simulates the same bodies with each object's
committed coacd parts and reads lower, the more so the deeper the hand penetrates (``MEASURED_BIAS``);
its numbers compare runs of this tool with each other, not with published tables.
"""

from __future__ import annotations

from typing import Any, Mapping

from graspeval.physics.config import SimConfig

__all__ = ["BIAS_STUDY", "COMPARABLE_PROTOCOL", "MEASURED_BIAS", "SD_KEYS", "provenance_of", "sd_key_tag",
           "sd_provenance", "sd_statement"]

COMPARABLE_PROTOCOL = "obman-exact"
BIAS_STUDY = "reports/benchmarks.md, section 'SD bias against obman-exact' (scripts/sd_bias_study.py)"
# the study's result per protocol in one clause (keep in step with the section when it is rerun)
MEASURED_BIAS = {
    "obman": ("it reads as obman-exact on hands that barely penetrate (PD < 1 mm: +0 % [-5, +6]) but 21-31 % lower "
              "on hands that penetrate 3-15 mm, so it can reorder methods that differ in penetration (on Table 1's "
              "rows it gives obman-exact's verdict on 6 of 10 pairs)"),
    "obman-vhacd": ("its mean is within its interval of obman-exact's at every PD (-4 to +1 %), but per sample it is "
                    "another decomposition (on Table 1's rows it gives obman-exact's verdict on 8 of 10 pairs)"),
}
# engine settings that change the number: all must be obman_train's (SimConfig's defaults) to compare
_ENGINE_KEYS = ("time_step", "n_steps", "solver_iterations", "gravity", "gravity_axis", "object_mass",
                "hand_friction", "hand_restitution", "object_friction", "object_restitution")
# metrics.json and per_sample.csv SD keys of the pybullet protocol run, and of the cross-check
SD_KEYS = ("sd_cm", "sd_single_cm", "sd_std_cm")
_CROSSCHECK_KEYS = {"sd_convex_hand_cm": "pybullet convex hand (cross-check)",
                    "sd_mujoco_cm": "MuJoCo convex hand (cross-check)"}


def _changed_settings(simulation: Mapping[str, Any]) -> list[str]:
    default = SimConfig().to_dict()
    out = []
    for key in _ENGINE_KEYS:
        value = simulation.get(key, default[key])
        ref = default[key]
        same = list(value) == list(ref) if isinstance(ref, (tuple, list)) else value == ref
        if not same:
            out.append(f"{key} {value} (obman_train: {list(ref) if isinstance(ref, tuple) else ref})")
    return out


def _why_not(simulation: Mapping[str, Any]) -> str | None:
    """None when the protocol run reproduces obman_train; else why it does not."""
    name = simulation.get("name")
    if name is None:
        return "a simulator other than graspeval's SD protocols"
    if simulation.get("hand_geometry", "concave") != "concave":
        return "screening mode: a convex hand, not the published concave mesh"
    changed = _changed_settings(simulation)
    if changed:
        return "engine settings other than obman_train's: " + ", ".join(changed)
    if name != COMPARABLE_PROTOCOL:
        parts = ("each object's committed coacd parts" if name == "obman"
                 else "V-HACD once per object in its model frame")
        return (f"protocol {name} ({parts}) where obman_train decomposes every posed object with V-HACD; "
                f"{MEASURED_BIAS.get(name, 'its bias is not measured')} ({BIAS_STUDY})")
    return None


def sd_statement(simulation: Mapping[str, Any] | None, runs: bool = True) -> str | None:
    """One sentence: which protocol sd_cm comes from and whether it is comparable to published SD; None: no SD.
    ``runs``: add what sd_cm and sd_single_cm are when the run has replicates."""
    if not simulation:
        return None
    return _statement(simulation, _why_not(simulation), runs)


def _statement(simulation: Mapping[str, Any], why: str | None, runs: bool) -> str:
    name = simulation.get("name", "custom")
    jitter = (simulation.get("jitter") or {}) if runs else {}
    runs_text = (f" sd_cm is the mean of {int(jitter['k']) + 1} runs (the scene translated by sub-millimetre "
                 "offsets); sd_single_cm is the single unperturbed run the published protocol makes."
                 if jitter.get("k") else "")
    if why is None:
        return (f"SD comes from protocol {name} (obman_train's simulation step for step, V-HACD on every pose) and "
                f"is comparable to published SD computed with obman_train's code.{runs_text}")
    return (f"SD comes from protocol {name} and is not comparable to published SD: {why}; to quote SD beside "
            f"published numbers, evaluate with --protocol {COMPARABLE_PROTOCOL}.{runs_text}")


def sd_provenance(simulation: Mapping[str, Any] | None) -> dict[str, Any] | None:
    """metrics.json ``sd_provenance``: per SD key its protocol, engine and comparable_to_published flag, and the
    run's ``statement`` (``sd_statement``). None when the run was not simulated (no SD).

    simulation: the run's ``protocol.simulation`` record (``SDSimulator.protocol``).
    """
    if not simulation:
        return None
    name = simulation.get("name", "custom")
    why = _why_not(simulation)
    comparable = why is None
    keys: dict[str, Any] = {k: {"protocol": name, "engine": "pybullet", "comparable_to_published": comparable}
                            for k in SD_KEYS}
    for key, engine in _CROSSCHECK_KEYS.items():
        keys[key] = {"protocol": "cross-check (convex hand, the default coacd parts)", "engine": engine,
                     "comparable_to_published": False}
    return {"protocol": name, "comparable_to_published": comparable, "reference": (
        "hassony2/obman_train, mano_train/simulation/simulate.py run_simulation"),
        "why_not": why, "statement": _statement(simulation, why, runs=True), "keys": keys}


def provenance_of(metrics: Mapping[str, Any]) -> dict[str, Any] | None:
    """A metrics.json document's ``sd_provenance``, made from its protocol record for runs written before it."""
    if metrics.get("sd_provenance") is not None:
        return dict(metrics["sd_provenance"])
    return sd_provenance((metrics.get("protocol") or {}).get("simulation"))


def sd_key_tag(provenance: Mapping[str, Any] | None, key: str) -> str:
    """' [protocol; (not) comparable to published]' for an SD key of ``provenance`` (``sd_provenance``), '' for
    another key or a run without SD; the cross-check's keys are tagged "cross-check"."""
    entry = ((provenance or {}).get("keys") or {}).get(key)
    if entry is None:
        return ""
    protocol = "cross-check" if entry["protocol"].startswith("cross-check") else entry["protocol"]
    return f" [{protocol}; {'' if entry['comparable_to_published'] else 'not '}comparable to published]"
