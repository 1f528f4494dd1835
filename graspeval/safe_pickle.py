"""Restricted unpickling of untrusted pickles (MANO models, HO3D annotations): numpy arrays and plain types only."""

from __future__ import annotations

import codecs
import io
import pickle
from pathlib import Path
from typing import Any

import numpy as np

try:  # numpy >= 2
    from numpy._core.multiarray import _reconstruct, scalar
except ImportError:  # pragma: no cover - numpy 1.x
    from numpy.core.multiarray import _reconstruct, scalar

__all__ = ["RestrictedUnpickler", "convert_stand_ins", "read_pickle_dict"]


class _ChumpyStandIn:
    """Captures the pickled state of a chumpy object; only its array ('x') is ever used."""

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        self.state: Any = None

    def __setstate__(self, state: Any) -> None:
        self.state = state

    def to_numpy(self) -> np.ndarray:
        state = self.state
        if isinstance(state, tuple) and state and isinstance(state[0], dict):
            state = state[0]  # (dict state, slot state)
        if isinstance(state, dict) and "x" in state:
            return np.asarray(convert_stand_ins(state["x"]))
        keys = sorted(state) if isinstance(state, dict) else type(state).__name__
        raise pickle.UnpicklingError(
            f"chumpy object without an array under 'x' (state keys: {keys}); cannot convert it"
        )


class _SparseStandIn:
    """Captures the pickled state of a scipy.sparse CSC or CSR matrix and densifies it with numpy."""

    column_major = True

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        self.state: dict = {}

    def __setstate__(self, state: Any) -> None:
        if not isinstance(state, dict):
            raise pickle.UnpicklingError(f"sparse matrix state: expected a dict, got {type(state).__name__}")
        self.state = state

    def to_numpy(self) -> np.ndarray:
        try:
            data = np.asarray(self.state["data"])
            indices = np.asarray(self.state["indices"], dtype=np.int64)
            indptr = np.asarray(self.state["indptr"], dtype=np.int64)
            shape = tuple(int(s) for s in self.state.get("_shape", self.state.get("shape")))
        except (KeyError, TypeError) as exc:
            raise pickle.UnpicklingError(f"sparse matrix state lacks {exc}") from None
        major = shape[1] if self.column_major else shape[0]
        if len(indptr) != major + 1:
            raise pickle.UnpicklingError(
                f"sparse matrix indptr: expected length {major + 1}, got {len(indptr)}"
            )
        dense = np.zeros(shape, dtype=data.dtype)
        counts = np.diff(indptr)
        outer = np.repeat(np.arange(major), counts)
        rows, cols = (indices, outer) if self.column_major else (outer, indices)
        np.add.at(dense, (rows, cols), data)
        return dense


class _CsrStandIn(_SparseStandIn):
    column_major = False


def _safe_encode(obj: str, encoding: str = "utf-8", errors: str = "strict") -> bytes:
    """``_codecs.encode`` as protocol-2 pickles use it for bytes, limited to the latin-1 codec."""
    if codecs.lookup(encoding).name != "iso8859-1":
        raise pickle.UnpicklingError(f"forbidden codec in pickle: {encoding!r}")
    return codecs.encode(obj, "latin-1", errors)


_STAND_INS = (_ChumpyStandIn, _SparseStandIn, _CsrStandIn)


def _safe_reconstructor(cls: type, base: type, state: Any) -> Any:
    """``copyreg._reconstructor`` (protocol 0/1 objects) for the stand-ins only."""
    if cls not in _STAND_INS or base is not object:
        raise pickle.UnpicklingError(f"forbidden reconstruction of {cls!r} from {base!r}")
    return cls()


_ALLOWED = {
    ("numpy.core.multiarray", "_reconstruct"): _reconstruct,
    ("numpy._core.multiarray", "_reconstruct"): _reconstruct,
    ("numpy.core.multiarray", "scalar"): scalar,
    ("numpy._core.multiarray", "scalar"): scalar,
    ("numpy", "ndarray"): np.ndarray,
    ("numpy", "dtype"): np.dtype,
    ("_codecs", "encode"): _safe_encode,
    ("copyreg", "_reconstructor"): _safe_reconstructor,
    ("copy_reg", "_reconstructor"): _safe_reconstructor,
    ("builtins", "object"): object,
    ("__builtin__", "object"): object,
    ("builtins", "set"): set,
    ("__builtin__", "set"): set,
    ("builtins", "frozenset"): frozenset,
    ("__builtin__", "frozenset"): frozenset,
}
_SPARSE_NAMES = {"csc_matrix": _SparseStandIn, "csc_array": _SparseStandIn,
                 "csr_matrix": _CsrStandIn, "csr_array": _CsrStandIn}


class RestrictedUnpickler(pickle.Unpickler):
    """Unpickler that builds numpy arrays and plain types only.

    chumpy objects become ``_ChumpyStandIn`` and scipy CSC/CSR matrices ``_SparseStandIn``, neither
    of which runs code; chumpy and scipy are never imported. Any other global raises
    ``pickle.UnpicklingError`` naming it, before anything from it is called.
    """

    def __init__(self, file: io.BufferedIOBase) -> None:
        super().__init__(file, encoding="latin1")

    def find_class(self, module: str, name: str) -> Any:
        if (module, name) in _ALLOWED:
            return _ALLOWED[(module, name)]
        if module == "chumpy" or module.startswith("chumpy."):
            return _ChumpyStandIn
        if module.startswith("scipy.sparse") and name in _SPARSE_NAMES:
            return _SPARSE_NAMES[name]
        raise pickle.UnpicklingError(f"forbidden global in pickle: {module}.{name}")


def convert_stand_ins(obj: Any) -> Any:
    """Replace stand-ins by numpy arrays, recursively through dicts, lists and tuples."""
    if isinstance(obj, _STAND_INS):
        return obj.to_numpy()
    if isinstance(obj, dict):
        return {key: convert_stand_ins(value) for key, value in obj.items()}
    if isinstance(obj, (list, tuple)):
        return type(obj)(convert_stand_ins(value) for value in obj)
    if isinstance(obj, np.ndarray) and obj.dtype == object:
        raise pickle.UnpicklingError("object arrays are not accepted in a pickle")
    return obj


def read_pickle_dict(path: str | Path) -> dict[str, Any]:
    """Read a pickle whose top level is a dict (latin1 Python-2 format accepted) through ``RestrictedUnpickler``.

    Args:
        path: the pickle file (a MANO model, an HO3D ``meta/*.pkl``).

    Returns:
        The pickled dict with chumpy and sparse members converted to dense numpy arrays.

    Raises:
        pickle.UnpicklingError: the file names a global outside the allowed numpy/chumpy/scipy set,
            or its top level is not a dict; the message names the file (and the key).
    """
    path = Path(path)
    with path.open("rb") as handle:
        raw = RestrictedUnpickler(handle).load()
    if not isinstance(raw, dict):
        raise pickle.UnpicklingError(f"{path}: expected a dict at the top level, got {type(raw).__name__}")
    out = {}
    for key, value in raw.items():
        try:
            out[key] = convert_stand_ins(value)
        except pickle.UnpicklingError as exc:
            raise pickle.UnpicklingError(f"{path}: {key}: {exc}") from None
    return out
