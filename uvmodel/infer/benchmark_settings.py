"""The settings of `uvmodel benchmark`'s table: option text parsed into the refine and fit configs, the settings that
selection records name put in (refused when a record was chosen on the scored split), the paper's-objective row's
setting, and the "selection" document that table.json keeps of it all."""

from __future__ import annotations

from dataclasses import fields, replace
from pathlib import Path
from typing import Any, Mapping

from graspeval.files import sha256_file
from uvmodel.infer.benchmark_stats import SELECTABLE
from uvmodel.infer.fit import FitConfig
from uvmodel.infer.records import cast_option, options_text
from uvmodel.infer.refine import RefineConfig, paper_objective
from uvmodel.infer.selection import SelectionError, read_selection, refuse_test_split, split_fingerprint, split_overlap

__all__ = ["TABLE_REFINE", "BenchmarkError", "paper_refine", "parse_options", "resolve_settings"]

# The refinement of the table when no selection record names one. Not a valid selection: its lr and max_steps were
# chosen on the demo split (the test split of `make demo`), only its w_kl on the validation split
# (reports/sweep/README.md); the table says that no record names the split that chose it.
TABLE_REFINE = "lr=1e-2,max_steps=100,region=proximity,w_kl=1e-4"


class BenchmarkError(ValueError):
    """Inputs, options or a benchmark folder that cannot be used (the message names them)."""


def parse_options(text: str, cls: type, where: str) -> Any:
    """``"lr=1e-2,max_steps=100"`` -> ``cls(lr=0.01, max_steps=100)`` (int, float, str fields only)."""
    known = {f.name: f for f in fields(cls)}
    defaults = cls()
    values: dict[str, Any] = {}
    for part in filter(None, (p.strip() for p in text.split(","))):
        name, sep, value = (s.strip() for s in part.partition("="))
        if not sep:
            raise BenchmarkError(f"{where} {text!r}: expected NAME=VALUE pairs separated by commas")
        if name not in known or not isinstance(getattr(defaults, name), (int, float, str)):
            simple = [n for n in known if isinstance(getattr(defaults, n), (int, float, str))]
            raise BenchmarkError(f"{where} {text!r}: unknown option {name!r}; expected one of {', '.join(simple)}")
        try:
            values[name] = cast_option(type(getattr(defaults, name)), name, value, f"{where} {text!r}")
        except ValueError as exc:
            raise BenchmarkError(str(exc)) from None
    try:
        return replace(defaults, **values)
    except ValueError as exc:
        raise BenchmarkError(f"{where} {text!r}: {exc}") from None


def resolve_settings(config: Any, data: Path, gt: Path, models: Mapping[str, Path],
                     trained: bool) -> tuple[Any, dict[str, Any]]:
    """``config`` (a ``uvmodel.infer.benchmark.BenchmarkConfig``) with the settings the selection records name put
    in, and table.json's "selection" document (the test split's fingerprint; per setting its value and the split
    that chose it, or its source when none did).

    Refused (BenchmarkError): a record chosen on (part of) the test split, a setting no benchmark option takes, a
    --refine or --fit that differs from the record's, checkpoints other than the ones a record chose.
    """
    try:
        chosen = read_selection(config.selection)
        test = split_fingerprint(data, gt)
        refuse_test_split(chosen, test)
    except SelectionError as exc:
        raise BenchmarkError(str(exc)) from None
    unknown = sorted(set(chosen) - set(SELECTABLE))
    if unknown:
        raise BenchmarkError(f"--selection {chosen[unknown[0]]['file']}: setting {unknown[0]!r} is not one the "
                             f"benchmark takes (expected {', '.join(SELECTABLE)})")
    settings: dict[str, dict[str, Any]] = {}
    values = {}
    for name, cls, default, source in (("refine", RefineConfig, TABLE_REFINE, "uvmodel benchmark's default (TABLE_REFINE)"),
                                       ("fit", FitConfig, "", "uvmodel fit's defaults")):
        given = getattr(config, name)
        if name in chosen:
            entry = chosen[name]
            picked = str(entry["value"])
            parse_options(picked, cls, f"--selection {entry['file']}: {name}")
            if given is not None and parse_options(given, cls, f"--{name}") != parse_options(picked, cls, name):
                raise BenchmarkError(f"--{name} {given!r}: the selection record {entry['file']} chose {picked!r} on "
                                     f"{entry['chosen_on']['data']}; give one or the other")
            values[name] = picked
            settings[name] = _chosen_entry(entry, picked)
            if name == "refine" and "vae_sha256" in entry:  # a refinement is chosen for one GraspVAE
                settings[name]["same_graspvae"] = not trained and entry["vae_sha256"] == sha256_file(models["graspvae"])
        else:
            values[name] = default if given is None else given
            settings[name] = {"value": values[name], "chosen_on": None,
                              "source": source if given is None else f"--{name} on the command line"}
    if "checkpoints" in chosen:
        entry = chosen["checkpoints"]
        want = entry["value"] if isinstance(entry["value"], dict) else {}
        got = {k: sha256_file(p) for k, p in models.items()} if not trained else {}
        wrong = sorted(k for k in want if got.get(k) != want[k])
        if trained or not want or wrong:
            raise BenchmarkError(f"--selection {entry['file']}: its checkpoints ({', '.join(sorted(want)) or 'none'}, "
                                 "by sha256) are not the ones this run uses"
                                 + (f" ({', '.join(wrong)} differ)" if wrong and not trained else " (--train)"))
        settings["checkpoints"] = _chosen_entry(entry, want)
    else:
        source = "trained by this run, --train" if trained else "--models"
        settings["checkpoints"] = {"value": {k: str(p) for k, p in models.items()}, "chosen_on": None,
                                   "source": source}
    if trained:  # the training splits are not chosen settings, but the table says whether they share samples
        for name, folder in (("train_data", config.train_data), ("val_data", config.val_data)):
            if folder and (Path(folder) / "gt.npz").is_file():
                why = split_overlap(split_fingerprint(Path(folder), Path(folder) / "gt.npz"), test)
                settings["checkpoints"][f"{name}_overlap"] = why
    doc = {"test_split": test, "records": list(config.selection), "settings": settings}
    return replace(config, **values), doc


def paper_refine(refine: str) -> str | None:
    """The refine options of the paper's-objective row (``refine``'s optimiser on L_KL + L_pene over the contact
    region, ``uvmodel.infer.refine.paper_objective``), or None when ``refine`` is that objective already."""
    config = parse_options(refine, RefineConfig, "--refine")
    paper = paper_objective(config)
    return None if paper == config or config.max_steps == 0 else options_text(paper)  # 0 steps: both decode z_0


def _chosen_entry(entry: Mapping[str, Any], value: Any) -> dict[str, Any]:
    """A selection record's entry as table.json keeps it (the candidates stay in the record)."""
    keep = ("chosen_on", "rule", "rule_text", "criterion", "sd", "reference", "file")
    return {"value": value, **{k: entry[k] for k in keep if k in entry}}
