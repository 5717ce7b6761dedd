"""Evaluated prompts kept on disk, shared by the processes of one machine (the sequential embedded path).

An episode's first request has a prompt of ~600–900 tokens of which the ``Llama``'s own KV cache
usually holds only the chat template's first few (the previous episode in that process was another
object or task). Reading it costs more than the answer (~125 prompt tokens per CPU-second at one
thread against ~55 tokens of answer). The worker processes of a grid play the same first prompts
over and over (every planner, fault and run of one object and task), each in its own process, so
the KV cells of such a prompt are written here once and loaded by any process that meets the same
prompt again:

- **what**: after a request that evaluated at least :data:`MIN_FRESH` prompt tokens, sequence 0's
  state (``llama_state_seq_get_data``: its KV cells, prompt and answer) with the token ids it holds;
- **key**: SHA-256 over the model's identity (:func:`~._weights.model_digest`, llama.cpp's version,
  the context size, the CPU features llama.cpp reports: a cache folder may be shared by machines)
  and the prompt's token ids — exact prompts only; the ``Llama``'s own prefix reuse does the rest;
- **loaded** when this prompt's entry is longer than what the context already shares with it; the
  cells past the prompt's last token but one are dropped and the rest is evaluated as before, so the
  logits come from a fresh pass;
- **the same numbers**: llama.cpp's CPU kernels give bit-identical KV cells and logits whether a
  prompt is evaluated in one pass or in chunks (``tests/llm/test_prefix_states.py`` checks it on the
  shipped model), which the ``Llama``'s own prefix reuse already relies on; a loaded state is
  therefore what evaluating the prompt would have computed;
- **files**: ``$CAUSALPLAN_CACHE_DIR/kv/<key>.kv`` (a header line of JSON, then the state), written
  to a temporary file and renamed, so a reader sees a whole file or none; a file that does not read
  back whole, or that llama.cpp refuses, is removed and the prompt evaluated; at most
  :data:`MAX_BYTES` are kept (the least recently used go first). ``$CAUSALPLAN_KV_STATES`` names another
  folder, or ``0`` turns it off.
"""

from __future__ import annotations

import ctypes
import hashlib
import json
import os
import tempfile
import time
from pathlib import Path
from typing import Any

#: Fresh prompt tokens a request must have evaluated for its state to be kept.
MIN_FRESH = 256
#: Bytes of states kept on disk (SmolLM2-135M: ~23 KB a cell, ~17 MB a first prompt).
MAX_BYTES = 1 << 30
ENV = "CAUSALPLAN_KV_STATES"
_MAGIC = b"causalplan-kv 1\n"


def states_dir() -> Path | None:
    """Where states are kept: ``$CAUSALPLAN_KV_STATES`` if it names a folder, none if it is ``0``/``off``,
    else ``kv`` in the user's cache folder."""
    value = os.environ.get(ENV, "").strip()
    if value.lower() in ("0", "false", "no", "off"):
        return None
    if value and value.lower() not in ("1", "true", "yes", "on"):
        return Path(value).expanduser()
    from causalplan.llm.cache import cache_dir

    return cache_dir() / "kv"


def state_key(model_key: str, prompt: list[int]) -> str:
    h = hashlib.sha256(model_key.encode("utf-8") + b"\0")
    h.update(json.dumps(prompt, separators=(",", ":")).encode("ascii"))
    return h.hexdigest()


class PrefixStates:
    """The states of one model (``model_key``) in ``folder``."""

    def __init__(self, folder: Path, model_key: str):
        self.folder = folder
        self.model_key = model_key
        self.loaded = 0  # prompts served from a state (for tests and benchmarks)
        self.saved = 0

    def _path(self, prompt: list[int]) -> Path:
        return self.folder / f"{state_key(self.model_key, prompt)}.kv"

    def load(self, lib: Any, llama: Any, prompt: list[int]) -> bool:
        """Put this prompt's kept state into ``llama``'s context (sequence 0) if there is one; True if done."""
        path = self._path(prompt)
        try:
            raw = path.read_bytes()
        except OSError:
            return False
        tokens = _parse(raw, self.model_key, prompt)
        if tokens is None:
            _remove(path)
            return False
        blob = raw[raw.index(b"\n", len(_MAGIC)) + 1 :]
        ctx = llama._ctx.ctx
        lib.llama_memory_clear(lib.llama_get_memory(ctx), True)
        buf = (ctypes.c_ubyte * len(blob)).from_buffer_copy(blob)
        if int(lib.llama_state_seq_set_data(ctx, buf, len(blob), 0)) != len(blob):
            lib.llama_memory_clear(lib.llama_get_memory(ctx), True)
            llama.n_tokens = 0
            _remove(path)
            return False
        llama.input_ids[: len(tokens)] = tokens
        llama.n_tokens = len(tokens)
        self.loaded += 1
        try:
            os.utime(path)  # recently used: kept longest
        except OSError:
            pass
        return True

    def save(self, lib: Any, llama: Any, prompt: list[int]) -> None:
        """Keep sequence 0's state (the prompt's cells and what follows them), unless already kept."""
        path = self._path(prompt)
        if path.exists():
            return
        ctx = llama._ctx.ctx
        size = int(lib.llama_state_seq_get_size(ctx, 0))
        if size <= 0:
            return
        buf = (ctypes.c_ubyte * size)()
        got = int(lib.llama_state_seq_get_data(ctx, buf, size, 0))
        if got <= 0:
            return
        held = [int(t) for t in llama.input_ids[: llama.n_tokens]]
        header = json.dumps({"model": self.model_key, "tokens": held, "bytes": got}, separators=(",", ":")).encode()
        try:
            self.folder.mkdir(parents=True, exist_ok=True)
            fd, tmp = tempfile.mkstemp(dir=self.folder, prefix=".kv-", suffix=".tmp")
            with os.fdopen(fd, "wb") as f:
                f.write(_MAGIC + header + b"\n")
                f.write(memoryview(buf)[:got])
            os.replace(tmp, path)
        except OSError:  # a full disk or a read-only cache: the prompt is evaluated next time
            try:
                os.unlink(tmp)
            except (OSError, UnboundLocalError):
                pass
            return
        self.saved += 1
        _trim(self.folder, MAX_BYTES)


def _parse(raw: bytes, model_key: str, prompt: list[int]) -> list[int] | None:
    """The token ids a state file holds, or None if it is not a whole state of this model and prompt."""
    if not raw.startswith(_MAGIC):
        return None
    end = raw.find(b"\n", len(_MAGIC))
    if end < 0:
        return None
    try:
        head = json.loads(raw[len(_MAGIC) : end])
        tokens = [int(t) for t in head["tokens"]]
        size = int(head["bytes"])
    except (ValueError, KeyError, TypeError):
        return None
    if head.get("model") != model_key or len(raw) - end - 1 != size or tokens[: len(prompt)] != prompt:
        return None
    return tokens


def _remove(path: Path) -> None:
    try:
        path.unlink()
    except OSError:
        pass


def _trim(folder: Path, max_bytes: int) -> None:
    """Remove the least recently used states beyond ``max_bytes`` (another process may remove some too)."""
    files = []
    for p in folder.glob("*.kv"):
        try:
            st = p.stat()
        except OSError:
            continue
        files.append((st.st_mtime, st.st_size, p))
    for p in folder.glob(".kv-*.tmp"):  # left by a process killed while writing (an hour is long past any write)
        try:
            if p.stat().st_mtime < time.time() - 3600:
                p.unlink()
        except OSError:
            continue
    total = sum(size for _, size, _ in files)
    for _, size, p in sorted(files, key=lambda x: x[0]):
        if total <= max_bytes:
            break
        _remove(p)
        total -= size
