"""The shared numpy input checks (graspeval.checks): expected against actual shape, named."""

from __future__ import annotations

import numpy as np
import pytest

from graspeval.checks import check_indices, check_shape, shape_text


def test_shape_text_names_free_sizes():
    assert shape_text((None, 3)) == "(*, 3)" and shape_text(("V", 3)) == "(V, 3)" and shape_text((5,)) == "(5,)"


def test_check_shape_returns_the_array_in_the_dtype_asked():
    out = check_shape("hand_verts", [[0, 0, 0], [1, 1, 1]], ("V", 3))
    assert out.dtype == np.float64 and out.shape == (2, 3)
    assert check_shape("faces", np.zeros((2, 3), np.int32), ("F", 3), dtype=None).dtype == np.int32


@pytest.mark.parametrize("value, shape, message", [
    (np.zeros((4, 2)), ("V", 3), "hand_verts: expected shape (V, 3), got (4, 2)"),
    (np.zeros(4), ("V", 3), "hand_verts: expected shape (V, 3), got (4,)"),
    (np.zeros((3, 4, 4)), (4, 4), "hand_verts: expected shape (4, 4), got (3, 4, 4)"),
])
def test_check_shape_names_key_expected_and_actual(value, shape, message):
    with pytest.raises(ValueError) as err:
        check_shape("hand_verts", value, shape)
    assert str(err.value) == message


def test_source_prefixes_the_message_and_indices_are_bounded():
    with pytest.raises(ValueError, match=r"^model.npz: weights: expected shape \(778, 16\), got \(778, 15\)$"):
        check_shape("weights", np.zeros((778, 15)), (778, 16), source="model.npz")
    check_indices("faces", np.array([0, 4]), 5)
    with pytest.raises(ValueError, match=r"^m: faces: expected indices in \[0, 4\], got \[0, 5\]$"):
        check_indices("faces", np.array([0, 5]), 5, source="m")
