"""Input checks shared by uvmodel's public functions: a tensor of the expected shape, or a clear ValueError."""

from __future__ import annotations

import torch

__all__ = ["ERR_DTYPE", "ERR_FLOAT", "ERR_NOT_TENSOR", "ERR_SHAPE", "FLOAT", "check_shape"]

ERR_NOT_TENSOR = "{name}: expected a torch.Tensor, got {actual}"
ERR_SHAPE = "{name}: expected shape {expected}, got {actual}"
ERR_DTYPE = "{name}: expected dtype {expected}, got {actual}"
ERR_FLOAT = "{name}: expected a float dtype, got {actual}"
FLOAT = "float"  # ``dtype=FLOAT``: any floating point dtype


def check_shape(name: str, value: torch.Tensor, shape: tuple, dtype: torch.dtype | str | None = None) -> None:
    """Raise ValueError unless ``value`` is a tensor of ``shape``; str entries of ``shape`` match any size.

    dtype: also require this dtype, or any floating point dtype with ``FLOAT``; None: any dtype.

    Example: ``check_shape("K", K, ("B", 3, 3))``, ``check_shape("betas", betas, (B, 10), torch.float64)``.
    """
    if not isinstance(value, torch.Tensor):
        raise ValueError(ERR_NOT_TENSOR.format(name=name, actual=type(value).__name__))
    if value.ndim != len(shape) or any(isinstance(s, int) and s != a for s, a in zip(shape, value.shape)):
        expected = "(" + ", ".join(str(s) for s in shape) + ")"
        raise ValueError(ERR_SHAPE.format(name=name, expected=expected, actual=tuple(value.shape)))
    if dtype == FLOAT:
        if not value.is_floating_point():
            raise ValueError(ERR_FLOAT.format(name=name, actual=value.dtype))
    elif dtype is not None and value.dtype != dtype:
        raise ValueError(ERR_DTYPE.format(name=name, expected=dtype, actual=value.dtype))
