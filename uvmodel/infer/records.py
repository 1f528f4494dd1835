"""The input records of resumable command folders (`uvmodel sweep`'s sweep.json, `uvmodel benchmark`'s
benchmark.json), compared key by key with a rerun's, and the options they hold, parsed and written back."""

from __future__ import annotations

import json
import math
from dataclasses import fields
from pathlib import Path
from typing import Any, Mapping

__all__ = ["SD_PROTOCOL", "SD_PROTOCOLS", "SD_REPLICATES", "cast_option", "changed_keys", "options_text"]

# Replicates of SD per sample in the table's evaluations and in sweeps: on the demo split's predictions, single
# runs leave a 95 % simulation-noise half-width of 0.08-0.27 cm on a row's mean SD (105 samples); K = 4 brings
# it to 0.04-0.12 cm at 5x the pybullet SD's CPU, K = 8 to 0.03-0.09 cm at 10x (reports/benchmarks.md,
# "SD chaos under float-level perturbation").
SD_REPLICATES = 4
# The SD protocol of the table's evaluations and of sweeps: obman-exact, the published code's (graspeval's default
# obman reads 21-31 % lower on hands that penetrate 3-15 mm and barely at all below 1 mm, so it ranks the refined
# Hand+Object row against the others differently from the published protocol: on 4 of the 10 pairs of Table 1's
# rows; reports/benchmarks.md, "SD bias against obman-exact"). With the hull cache its cost is about obman's: the
# rows share their object poses, so V-HACD runs once per pose and replicate for the whole table.
SD_PROTOCOL = "obman-exact"
SD_PROTOCOLS = ("obman", "obman-vhacd", "obman-exact")  # graspeval.physics.simulator.PROTOCOLS (not imported here)


def changed_keys(path: Path, record: Mapping[str, Any]) -> list[str]:
    """The keys of ``record`` whose value differs from the one in the JSON file ``path`` ([] when there is none)."""
    if not Path(path).is_file():
        return []
    old = json.loads(Path(path).read_text())
    return [k for k in record if old.get(k) != record[k]]


def cast_option(kind: type, name: str, text: str, where: str) -> Any:
    """``text`` as the option's type (an int may be written 1e3), finite; ValueError naming ``where`` otherwise."""
    try:
        value = kind(float(text)) if kind is int and float(text).is_integer() else kind(text)
    except ValueError:
        raise ValueError(f"{where}: {name}={text!r} is not a {kind.__name__}") from None
    if isinstance(value, float) and not math.isfinite(value):
        raise ValueError(f"{where}: {name}={text!r} is not finite")
    return value


def options_text(options: Any) -> str:
    """A frozen options dataclass as ``"name=value,..."``: the fields that differ from the class's defaults, in
    field order (floats by repr, so the text parses back to the same value); "" when all are defaults."""
    defaults = type(options)()
    parts = []
    for f in fields(options):
        value = getattr(options, f.name)
        if value != getattr(defaults, f.name):
            parts.append(f"{f.name}={value!r}" if isinstance(value, float) else f"{f.name}={value}")
    return ",".join(parts)
