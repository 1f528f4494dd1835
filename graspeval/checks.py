"""Input checks shared by graspeval's public functions: an array of the expected shape, or a clear ValueError."""

from __future__ import annotations

from typing import Sequence

import numpy as np

__all__ = ["ERR_INDICES", "ERR_SHAPE", "check_indices", "check_shape", "shape_text"]

ERR_SHAPE = "{key}: expected shape {expected}, got {actual}"
ERR_INDICES = "{key}: expected indices in [0, {last}], got [{lo}, {hi}]"


def shape_text(shape: Sequence[int | str | None]) -> str:
    """``(None, 3)`` -> ``'(*, 3)'``; str entries are size names: ``('V', 3)`` -> ``'(V, 3)'``."""
    parts = ["*" if s is None else str(s) for s in shape]
    return "(" + ", ".join(parts) + ("," if len(parts) == 1 else "") + ")"


def _prefixed(source: str | None, text: str) -> str:
    return text if source is None else f"{source}: {text}"


def check_shape(key: str, value, shape: Sequence[int | str | None], *, dtype=np.float64,
                source: str | None = None) -> np.ndarray:
    """``value`` as an array of ``dtype`` (None: as it is), or ValueError naming ``key`` and both shapes.

    ``shape`` entries: an int must match; None or a str (a size's name, e.g. ``"V"``) match any size.
    ``source`` (a file, a sample) prefixes the message. Example: ``check_shape("hand_verts", v, ("V", 3))``.
    """
    array = np.asarray(value) if dtype is None else np.asarray(value, dtype=dtype)
    if array.ndim != len(shape) or any(isinstance(s, int) and s != a for s, a in zip(shape, array.shape)):
        raise ValueError(_prefixed(source, ERR_SHAPE.format(key=key, expected=shape_text(shape),
                                                            actual=array.shape)))
    return array


def check_indices(key: str, indices: np.ndarray, upper: int, *, source: str | None = None) -> None:
    """ValueError unless every entry of ``indices`` lies in [0, upper)."""
    if indices.size and (indices.min() < 0 or indices.max() >= upper):
        raise ValueError(_prefixed(source, ERR_INDICES.format(key=key, last=upper - 1, lo=indices.min(),
                                                              hi=indices.max())))
