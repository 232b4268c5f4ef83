"""taskrl.atomic.write_atomic: the target holds the old or the whole new content, never a part,
and no temporary file is left behind."""

from __future__ import annotations

import numpy as np
import pytest

from taskrl.atomic import TMP_SUFFIX, write_atomic


@pytest.mark.parametrize("content", [b"\x00bytes\xff", "text é\n"])
def test_bytes_and_text_replace_the_file_and_leave_no_temporary(tmp_path, content):
    path = tmp_path / "sub" / "f.txt"  # the parent is created
    write_atomic(path, "old")
    write_atomic(path, content)
    want = content if isinstance(content, bytes) else content.encode()
    assert path.read_bytes() == want
    assert sorted(p.name for p in path.parent.iterdir()) == ["f.txt"]


def test_a_writer_function_gets_the_open_binary_file(tmp_path):
    path = tmp_path / "a.npz"
    write_atomic(path, lambda f: np.savez(f, x=np.arange(3)))
    with np.load(path) as data:
        np.testing.assert_array_equal(data["x"], np.arange(3))


def test_a_failing_writer_keeps_the_old_file_and_removes_its_temporary(tmp_path):
    path = tmp_path / "ckpt.npz"
    write_atomic(path, b"complete old file")

    def half_then_fail(f):
        f.write(b"half of the new")
        raise RuntimeError("killed mid-write")

    with pytest.raises(RuntimeError, match="killed mid-write"):
        write_atomic(path, half_then_fail, fsync=False)
    assert path.read_bytes() == b"complete old file"
    assert not list(tmp_path.glob("*" + TMP_SUFFIX))
