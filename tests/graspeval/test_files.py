"""The base floor's one atomic writer and content hash (graspeval.files)."""

from __future__ import annotations

import hashlib
import os
import stat

import numpy as np
import pytest

from graspeval import files


def test_writes_text_and_bytes_and_leaves_nothing_else(tmp_path):
    files.atomic_write_text(tmp_path / "a" / "doc.json", "{}\n")
    files.atomic_write_bytes(tmp_path / "a" / "blob.bin", b"\x00\x01")
    assert sorted(p.name for p in (tmp_path / "a").iterdir()) == ["blob.bin", "doc.json"]
    assert (tmp_path / "a" / "doc.json").read_bytes() == b"{}\n"
    assert stat.S_IMODE(os.stat(tmp_path / "a" / "doc.json").st_mode) == files.FILE_MODE


def test_the_temporary_keeps_the_suffix_so_numpy_does_not_append_one(tmp_path):
    path = files.atomic_write(tmp_path / "parts.npz", lambda tmp: np.savez(tmp, x=np.arange(3)))
    assert [p.name for p in tmp_path.iterdir()] == ["parts.npz"]
    with np.load(path, allow_pickle=False) as data:
        assert data["x"].tolist() == [0, 1, 2]


@pytest.mark.parametrize("error", [OSError("disk full"), KeyboardInterrupt()])
def test_a_failed_write_keeps_the_old_file_and_removes_the_temporary(tmp_path, error):
    target = tmp_path / "metrics.json"
    target.write_text("old")

    def broken(tmp):
        tmp.write_text("half")
        raise error

    with pytest.raises(type(error)):
        files.atomic_write(target, broken)
    assert [p.name for p in tmp_path.iterdir()] == ["metrics.json"] and target.read_text() == "old"


def test_sha256_file_equals_hashlib(tmp_path):
    data = os.urandom(3 << 20)
    (tmp_path / "f").write_bytes(data)
    assert files.sha256_file(tmp_path / "f") == hashlib.sha256(data).hexdigest()
