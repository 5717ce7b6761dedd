"""What the embedded paths share over llama.cpp's low-level API: a context, and prompt-prefix length.

Used by candidate scoring (:mod:`._score`), the sequential path's KV-cache accounting
(:mod:`.embedded`, :mod:`._decode`) and the kernel benchmarks; ``llama_cpp`` is imported only when a
context is made.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

from causalplan.errors import BackendError


def common_prefix(a: Sequence[int], b: Sequence[int]) -> int:
    """How many leading tokens ``a`` and ``b`` share."""
    n = min(len(a), len(b))
    i = 0
    # compare in blocks first (prompts share hundreds of tokens)
    while i + 64 <= n and list(a[i : i + 64]) == list(b[i : i + 64]):
        i += 64
    while i < n and a[i] == b[i]:
        i += 1
    return i


def new_context(
    llama: Any, *, n_ctx: int, n_batch: int, n_seq_max: int, n_threads: int, unified: bool, flash_attn: bool | None = False,
    what: str = "llama.cpp",
) -> Any:
    """A llama.cpp context over ``llama``'s weights: ``n_ctx`` KV cells for ``n_seq_max`` sequences,
    unified or one stream per sequence, ``n_batch`` tokens per micro-batch, no embeddings
    (``flash_attn`` None: llama.cpp's default)."""
    import llama_cpp

    params = llama_cpp.llama_context_default_params()
    params.n_ctx = n_ctx
    params.n_batch = params.n_ubatch = n_batch
    params.n_seq_max = n_seq_max
    params.n_threads = params.n_threads_batch = n_threads
    params.kv_unified = unified
    params.embeddings = False
    params.no_perf = False
    if flash_attn is not None:  # None: llama.cpp's default
        params.flash_attn_type = (
            llama_cpp.LLAMA_FLASH_ATTN_TYPE_ENABLED if flash_attn else llama_cpp.LLAMA_FLASH_ATTN_TYPE_DISABLED
        )
    ctx = llama_cpp.llama_init_from_model(llama._model.model, params)
    if ctx is None:
        raise BackendError(f"cannot create a {what} context ({n_ctx} cells, {n_seq_max} sequences)")
    return ctx
