"""The one content digest of a file (object files, answer files, GGUF models): stdlib only.

:func:`file_digest` is the SHA-256 of a small file's whole content; for a file over
:data:`WHOLE_FILE_LIMIT` (a model) of its size and its first and last MiB, so gigabytes are
never read. It depends on the content only — not on the file's name, folder or mtime: the
same bytes under two names have one digest. It is memoised per (path, size, mtime): the
mtime decides when the file is read again, it is not part of the digest.
"""

from __future__ import annotations

import hashlib
import os
import threading
from pathlib import Path

#: Files up to this size are hashed whole; bigger ones by their size and first and last :data:`CHUNK`.
WHOLE_FILE_LIMIT = 16 * 2**20
CHUNK = 2**20

_LOCK = threading.Lock()
_MEMO: dict[tuple[str, int, int], str] = {}


def file_digest(path: str | os.PathLike[str]) -> str:
    """64 hex digits of SHA-256 of the file's content (see the module docstring); OSError if unreadable."""
    p = Path(path).expanduser().resolve()
    st = p.stat()
    key = (str(p), st.st_size, st.st_mtime_ns)
    with _LOCK:
        if key in _MEMO:
            return _MEMO[key]
    h = hashlib.sha256()
    with p.open("rb") as f:
        if st.st_size <= WHOLE_FILE_LIMIT:
            h.update(f.read())
        else:
            h.update(f"size={st.st_size};".encode())
            h.update(f.read(CHUNK))
            f.seek(st.st_size - CHUNK)
            h.update(f.read(CHUNK))
    digest = h.hexdigest()
    with _LOCK:
        _MEMO[key] = digest
    return digest
