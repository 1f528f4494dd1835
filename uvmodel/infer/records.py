"""The input records of resumable command folders (`uvmodel sweep`'s sweep.json, `uvmodel benchmark`'s
benchmark.json): written atomically, compared key by key with a rerun's."""

from __future__ import annotations

import json
import math
import os
from pathlib import Path
from typing import Any, Mapping

__all__ = ["cast_option", "changed_keys", "write_json_atomic"]


def changed_keys(path: Path, record: Mapping[str, Any]) -> list[str]:
    """The keys of ``record`` whose value differs from the one in the JSON file ``path`` ([] when there is none)."""
    if not Path(path).is_file():
        return []
    old = json.loads(Path(path).read_text())
    return [k for k in record if old.get(k) != record[k]]


def write_json_atomic(path: Path, doc: Mapping[str, Any]) -> None:
    """Write ``doc`` as indented JSON through a temporary file and a rename (never half a file)."""
    path = Path(path)
    tmp = path.with_name(f".{path.name}.tmp")
    tmp.write_text(json.dumps(doc, indent=1) + "\n")
    os.replace(tmp, path)


def cast_option(kind: type, name: str, text: str, where: str) -> Any:
    """``text`` as the option's type (an int may be written 1e3), finite; ValueError naming ``where`` otherwise."""
    try:
        value = kind(float(text)) if kind is int and float(text).is_integer() else kind(text)
    except ValueError:
        raise ValueError(f"{where}: {name}={text!r} is not a {kind.__name__}") from None
    if isinstance(value, float) and not math.isfinite(value):
        raise ValueError(f"{where}: {name}={text!r} is not finite")
    return value
