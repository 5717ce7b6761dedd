"""Scoring candidate answers in one batched pass (planner option ``policy: score``).

The log-likelihood of each candidate text as the answer to a prompt, Σ_t log p(c_t | prompt, c_<t),
for every candidate at once, with llama.cpp's low-level API:

- one context of its own with a unified KV cache and one sequence per candidate (+ sequence 0);
- sequence 0 holds the prompt but its last token; what it shares with the previous call's prompt
  stays in the cache (an episode's next prompt extends its last one: only the new history is read);
- each candidate's sequence is a copy of sequence 0 (``llama_memory_seq_cp``: in a unified cache
  the prompt's cells are only tagged, not copied or evaluated again);
- the candidates go in as a **trie**: the prompt's last token and every token of a prefix several
  candidates share (``{"next_step": {"action": "Connect", "parts": ["Frame", ``) are one batch entry
  carrying all their sequence ids, evaluated once, with logits wherever a next candidate token is
  predicted; for the bicycle's 78 candidates that is ~4× fewer tokens than one row per candidate
  token, and a shorter cache for every token to attend to. The entries go through the model
  ``n_batch`` per forward pass, so the weights are read once per pass for all of them;
- afterwards the candidates' sequences are dropped; sequence 0 stays for the next call.

Every forward pass has many outputs, so the kernels are those of a batch: llama.cpp computes a
single-output pass with other kernels, and a candidate's score differs from scoring it alone by that
rounding (logits off by up to ~0.6, ≤ 0.35 nats seen on a score).
"""

from __future__ import annotations

import math
import threading
import time
from collections.abc import Sequence
from typing import Any

import numpy as np

from causalplan.errors import BackendError

from ._llama import common_prefix, new_context

#: llama.cpp's limit on sequences per context; larger candidate sets are scored in groups.
MAX_SEQUENCES = 250


class ScoreContext:
    """A llama.cpp context for scoring; not thread-safe by itself (:func:`score` holds the module lock)."""

    def __init__(self, llama: Any, *, n_threads: int, n_ctx: int, n_seq: int, n_batch: int = 512):
        import llama_cpp

        self.lib = llama_cpp
        self.llama = llama
        self.n_vocab = int(llama_cpp.llama_vocab_n_tokens(llama._model.vocab))
        self.n_ctx, self.n_seq, self.n_batch = int(n_ctx), int(n_seq), int(n_batch)
        ctx = new_context(
            llama, n_ctx=self.n_ctx, n_batch=self.n_batch, n_seq_max=self.n_seq, n_threads=n_threads, unified=True,
            flash_attn=None, what="scoring llama.cpp",
        )
        self.ctx = ctx
        self.mem = llama_cpp.llama_get_memory(ctx)
        self.batch = llama_cpp.llama_batch_init(self.n_batch, 0, self.n_seq)  # a trie node carries many sequence ids
        self.held: list[int] = []  # the tokens sequence 0 holds

    def close(self) -> None:
        self.lib.llama_batch_free(self.batch)
        self.lib.llama_free(self.ctx)

    def fits(self, prompt: Sequence[int], cands: Sequence[Sequence[int]]) -> bool:
        return _cells(prompt, cands) <= self.n_ctx and len(cands) + 1 <= self.n_seq

    def score(self, prompt: Sequence[int], cands: Sequence[Sequence[int]]) -> tuple[list[float], int, int]:
        """Log-likelihoods of ``cands`` after ``prompt``; also the prompt tokens reused and the tokens decoded."""
        lib = self.lib
        head = list(prompt[:-1])
        keep = common_prefix(self.held, head)
        lib.llama_memory_seq_rm(self.mem, 0, keep, -1)
        lib.llama_memory_seq_keep(self.mem, 0)  # drops what an interrupted call left in the candidates' sequences
        self.held = head[:keep]
        decoded = 0
        self._run([(t, keep + i, [0], False) for i, t in enumerate(head[keep:])], {})
        decoded += len(head) - keep
        self.held = head
        for c, _ in enumerate(cands):
            lib.llama_memory_seq_cp(self.mem, 0, c + 1, -1, -1)
        # the candidates as a trie: a token shared by several candidates' prefixes is one batch entry
        # carrying all their sequence ids, so it is evaluated once and every candidate below it sees it
        nodes: list[tuple[int, int, list[int]]] = [(prompt[-1], len(head), list(range(1, len(cands) + 1)))]
        child: dict[tuple[int, int], int] = {}  # (node, token) -> node
        paths: list[list[int]] = []  # per candidate: the node whose logits predict each of its tokens
        for c, toks in enumerate(cands):
            at, path = 0, []
            for t in toks:
                path.append(at)
                nxt = child.get((at, t))
                if nxt is None:
                    nxt = child[(at, t)] = len(nodes)
                    nodes.append((t, nodes[at][1] + 1, []))
                nodes[nxt][2].append(c + 1)
                at = nxt
            paths.append(path)
        want: dict[int, list[int]] = {}  # node -> the tokens its logits predict (its children's)
        for parent, tok in child:
            want.setdefault(parent, []).append(tok)
        items = [(tok, pos, seqs, i in want) for i, (tok, pos, seqs) in enumerate(nodes)]  # parents come first
        rows = self._run(items, want)
        logliks = [sum(rows[n][t] for n, t in zip(path, toks, strict=True)) for path, toks in zip(paths, cands, strict=True)]
        decoded += len(items)
        lib.llama_memory_seq_keep(self.mem, 0)  # the candidates' sequences go; the prompt stays for the next call
        return logliks, keep, decoded

    def _run(self, items: list[tuple[int, int, list[int], bool]], want: dict[int, list[int]]) -> dict[int, dict[int, float]]:
        """Decode ``items`` (token, position, sequence ids, output) ``n_batch`` at a time; for each
        output item, the log-probabilities of the tokens ``want`` lists for it."""
        lib, b = self.lib, self.batch
        rows: dict[int, dict[int, float]] = {}
        for start in range(0, len(items), self.n_batch):
            chunk = items[start : start + self.n_batch]
            outs = []
            for i, (tok, pos, seqs, out) in enumerate(chunk):
                b.token[i] = tok
                b.pos[i] = pos
                b.n_seq_id[i] = len(seqs)
                for j, seq in enumerate(seqs):
                    b.seq_id[i][j] = seq
                b.logits[i] = 1 if out else 0
                if out:
                    outs.append(i)
            b.n_tokens = len(chunk)
            ret = lib.llama_decode(self.ctx, b)
            if ret != 0:
                raise BackendError(f"llama_decode returned {ret} while scoring ({self.n_ctx} KV cells)")
            for i in outs:
                row = np.ctypeslib.as_array(lib.llama_get_logits_ith(self.ctx, i), shape=(self.n_vocab,)).astype(np.float64)
                top = float(row.max())
                lse = top + math.log(float(np.exp(row - top).sum()))
                rows[start + i] = {t: float(row[t]) - lse for t in want[start + i]}
        return rows


def _cells(prompt: Sequence[int], cands: Sequence[Sequence[int]]) -> int:
    """KV cells a call may need: the prompt and every candidate's own row of tokens (the trie needs at most that)."""
    return len(prompt) + sum(len(c) + 1 for c in cands) + 8


_CONTEXTS: dict[tuple[int, int], ScoreContext] = {}
_LOCK = threading.Lock()


def score(
    llama: Any, prompt: Sequence[int], cands: Sequence[Sequence[int]], n_threads: int
) -> tuple[list[float], int, int, float]:
    """Log-likelihoods (groups of :data:`MAX_SEQUENCES` candidates), prompt tokens reused, tokens decoded, seconds."""
    t0 = time.perf_counter()
    logliks: list[float] = []
    reused = decoded = 0
    for g in range(0, len(cands), MAX_SEQUENCES):
        group = cands[g : g + MAX_SEQUENCES]
        key = (id(llama), n_threads)
        with _LOCK:
            ctx = _CONTEXTS.get(key)
            if ctx is None or not ctx.fits(prompt, group):
                if ctx is not None:
                    ctx.close()
                n_ctx = max(4096, 1 << math.ceil(math.log2(_cells(prompt, group))))
                ctx = _CONTEXTS[key] = ScoreContext(llama, n_threads=n_threads, n_ctx=n_ctx, n_seq=MAX_SEQUENCES + 1)
            # scored under the same lock: another thread's call may close this context to make a larger one
            values, kept, n = ctx.score(prompt, group)
        logliks += values
        reused = reused or kept
        decoded += n
    return logliks, reused, decoded, time.perf_counter() - t0
