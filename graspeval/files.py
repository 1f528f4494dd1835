"""Files on the base floor: content hashes of inputs and the one atomic writer every module uses."""

from __future__ import annotations

import hashlib
import os
import tempfile
from pathlib import Path
from typing import Callable

__all__ = ["atomic_write", "atomic_write_bytes", "atomic_write_text", "sha256_file"]

FILE_MODE = 0o644  # mkstemp makes owner-only files; runs, datasets and checkpoints are meant to be shared


def sha256_file(path: str | Path) -> str:
    """Hex SHA-256 of a file's bytes, read in 1 MiB blocks."""
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def atomic_write(path: str | Path, write: Callable[[Path], object]) -> Path:
    """``write(tmp)`` on a fresh temporary file beside ``path``, then rename it onto ``path``.

    A reader never sees a partial file, and a crash or Ctrl-C leaves no temporary behind: the
    temporary has a unique name (two writers never share it), keeps ``path``'s suffix (``np.savez``
    would otherwise append ``.npz``), is flushed to disk before the rename and is removed on any
    failure, the exception propagating. Parent folders are made. Returns ``path``.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, name = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=f".tmp{path.suffix}")
    os.close(fd)
    tmp = Path(name)
    try:
        write(tmp)
        fd = os.open(tmp, os.O_RDONLY)
        try:
            os.fsync(fd)
        finally:
            os.close(fd)
        os.chmod(tmp, FILE_MODE)
        os.replace(tmp, path)
    finally:
        if tmp.exists():
            tmp.unlink()
    return path


def atomic_write_bytes(path: str | Path, data: bytes) -> Path:
    """Write ``data`` to ``path`` atomically (``atomic_write``)."""
    return atomic_write(path, lambda tmp: tmp.write_bytes(data))


def atomic_write_text(path: str | Path, text: str, encoding: str = "utf-8") -> Path:
    """Write ``text`` to ``path`` atomically (``atomic_write``), with no newline translation."""
    return atomic_write(path, lambda tmp: tmp.write_bytes(text.encode(encoding)))
