"""The one content digest (causalplan.digest.file_digest): content only, memoised per path, size and mtime."""

from __future__ import annotations

import hashlib
import os

import pytest

from causalplan import digest
from causalplan.digest import file_digest


def test_same_content_under_two_names_has_one_digest(tmp_path):
    a, b = tmp_path / "a.json", tmp_path / "sub" / "other-name.gguf"
    b.parent.mkdir()
    a.write_bytes(b"[1, 2, 3]\n" * 100)
    b.write_bytes(a.read_bytes())
    os.utime(b, ns=(0, 10**9))  # another mtime too
    assert file_digest(a) == file_digest(b) == hashlib.sha256(a.read_bytes()).hexdigest()


def test_one_byte_changed_in_the_middle_of_a_small_file_changes_the_digest(tmp_path):
    a, b = tmp_path / "a", tmp_path / "b"
    data = bytearray(os.urandom(3 * 2**20))  # over the 1 MiB ends: the middle counts for small files
    a.write_bytes(bytes(data))
    data[len(data) // 2] ^= 0x01
    b.write_bytes(bytes(data))
    assert file_digest(a) != file_digest(b)


def test_a_big_file_is_hashed_by_size_and_ends(tmp_path, monkeypatch):
    monkeypatch.setattr(digest, "WHOLE_FILE_LIMIT", 2 * digest.CHUNK)
    a, b, c = tmp_path / "a", tmp_path / "b", tmp_path / "c"
    data = bytearray(os.urandom(3 * digest.CHUNK))
    a.write_bytes(bytes(data))
    data[len(data) // 2] ^= 0x01  # the unread middle
    b.write_bytes(bytes(data))
    data[-1] ^= 0x01
    c.write_bytes(bytes(data))
    assert file_digest(a) == file_digest(b) != file_digest(c)


def test_the_memo_rereads_a_file_whose_mtime_changed(tmp_path):
    a = tmp_path / "a"
    a.write_bytes(b"one")
    first = file_digest(a)
    st = a.stat()
    a.write_bytes(b"two")  # same size
    os.utime(a, ns=(st.st_atime_ns, st.st_mtime_ns))
    assert file_digest(a) == first  # same path, size and mtime: served from the memo
    os.utime(a, ns=(st.st_atime_ns, st.st_mtime_ns + 10**9))
    assert file_digest(a) == hashlib.sha256(b"two").hexdigest() != first
    with pytest.raises(OSError):
        file_digest(tmp_path / "missing")
