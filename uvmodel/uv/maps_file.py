"""The maps file of `uvmodel predict --save-maps` (RGB2UV's P_hat, M_con, texture per sample), read back."""

from __future__ import annotations

from pathlib import Path

import numpy as np

__all__ = ["MAPS_KEYS", "load_maps"]

MAPS_KEYS = ("sample_id", "uv", "contact_prob", "root_depth", "image_size")  # what a reader needs of the file


def load_maps(path: Path | None) -> dict | None:
    """The arrays of a ``uvmodel predict --save-maps`` file (numpy, no pickles), or None."""
    if path is None:
        return None
    with np.load(path, allow_pickle=False) as data:
        missing = [k for k in MAPS_KEYS if k not in data.files]
        if missing:
            raise ValueError(f"{path}: not a `uvmodel predict --save-maps` file (missing {', '.join(missing)})")
        return {k: data[k] for k in data.files}
