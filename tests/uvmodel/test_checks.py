"""uvmodel.checks: the one tensor shape (and dtype) check, its messages tested literally."""

import numpy as np
import pytest
import torch

from uvmodel.checks import FLOAT, check_shape


def test_shape_entries_are_sizes_or_names():
    check_shape("K", torch.zeros(2, 3, 3), ("B", 3, 3))
    with pytest.raises(ValueError, match=r"^K: expected shape \(B, 3, 3\), got \(2, 3\)$"):
        check_shape("K", torch.zeros(2, 3), ("B", 3, 3))
    with pytest.raises(ValueError, match=r"^K: expected shape \(2, 3, 3\), got \(1, 3, 3\)$"):
        check_shape("K", torch.zeros(1, 3, 3), (2, 3, 3))
    with pytest.raises(ValueError, match="^K: expected a torch.Tensor, got ndarray$"):
        check_shape("K", np.zeros((2, 3, 3)), ("B", 3, 3))


def test_dtype_exact_or_any_float():
    check_shape("x", torch.zeros(2, dtype=torch.float64), ("B",), torch.float64)
    check_shape("x", torch.zeros(2, dtype=torch.float16), ("B",), FLOAT)
    with pytest.raises(ValueError, match="^x: expected dtype torch.float64, got torch.float32$"):
        check_shape("x", torch.zeros(2), ("B",), torch.float64)
    with pytest.raises(ValueError, match="^x: expected a float dtype, got torch.int64$"):
        check_shape("x", torch.zeros(2, dtype=torch.long), ("B",), FLOAT)
    with pytest.raises(ValueError, match=r"^x: expected shape \(3\), got \(2,\)$"):  # shape before dtype
        check_shape("x", torch.zeros(2, dtype=torch.long), (3,), FLOAT)
