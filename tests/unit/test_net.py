"""atomic_write (eleves_cir/net.py): a new file gets the permissions open() would give it, a
replaced file keeps its own, and a failed write leaves neither a file nor a temporary."""

import os
import stat

import pytest

from eleves_cir.net import atomic_write


def _mode(path):
    return stat.S_IMODE(path.stat().st_mode)


def test_a_new_file_gets_the_umask_permissions_not_mkstemps(tmp_path):
    mask = os.umask(0o022)
    try:
        atomic_write(tmp_path / "out.csv", "a,b\n")
        assert _mode(tmp_path / "out.csv") == 0o644
    finally:
        os.umask(mask)


def test_a_replaced_file_keeps_its_permissions(tmp_path):
    path = tmp_path / "model.net"
    path.write_text("old\n")
    path.chmod(0o640)
    atomic_write(path, b"new\n")
    assert path.read_bytes() == b"new\n"
    assert _mode(path) == 0o640


def test_a_failed_write_leaves_nothing(tmp_path):
    with pytest.raises(TypeError):
        atomic_write(tmp_path / "x.txt", 12345)  # not text, not bytes
    assert list(tmp_path.iterdir()) == []
