"""Atomic writes: all or nothing, with ordinary file permissions."""

from __future__ import annotations

import os
import stat

import pytest

from torch_mapirl._atomic import atomic_write, atomic_write_text


def test_written_file_has_umask_permissions(tmp_path):
    path = tmp_path / "result.json"
    atomic_write_text(path, "{}\n")
    umask = os.umask(0)
    os.umask(umask)
    assert stat.S_IMODE(os.stat(path).st_mode) == 0o666 & ~umask
    assert path.read_text() == "{}\n"


def test_a_failed_write_keeps_the_old_file_and_leaves_no_temporary(tmp_path):
    path = tmp_path / "result.json"
    atomic_write_text(path, "old\n")

    def broken(stream):
        stream.write("half")
        raise RuntimeError("killed mid-write")

    with pytest.raises(RuntimeError, match="killed mid-write"):
        atomic_write(path, broken, mode="w")
    assert path.read_text() == "old\n" and os.listdir(tmp_path) == ["result.json"]
