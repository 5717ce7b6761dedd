"""Batched decoding for the embedded backend: one llama.cpp context, many sequences.

Requests from many threads (the episodes of a grid, the k samples of a step) are decoded
together: every forward pass of the model carries one new token of every sequence that is
generating, plus chunks of the prompts still being read, so the cost of reading the weights
(what bounds a small model on a CPU) is shared by all of them.

How it works (llama.cpp's low-level API through llama-cpp-python's ctypes bindings):

- **One context, ``slots`` sequences** (``llama_batch_init`` / ``llama_decode`` with a
  sequence id per token), each in a KV *stream* of its own (``kv_unified`` off, the default):
  a token attends only to its own sequence's cells. In a *unified* cache (``unified=True``) all
  sequences share one pool of cells and llama.cpp's attention runs over every used cell, masking
  the other sequences' — with 8 sequences of ~900 prompt tokens that made decoding 2–3× slower
  here (``benchmarks/llm_kernels.py`` measures the kernels; the issue-13 replay of 28 requests
  took 87.6 s unified against 60.5 s in streams, 1 thread).
- **Prefix reuse.** A request goes to the free sequence whose tokens share the longest prefix
  with its prompt (an episode's next prompt extends its last one: only the new history entry is
  read). If another sequence — or a *pinned prefix* — shares more, that prefix is copied
  (``llama_memory_seq_cp``: a copy of the stream, trimmed; in a unified cache it only tags the
  cells) instead of evaluated.
  When two requests share a prefix, the engine pins it in a spare sequence id (the system
  prompt and the object description of an object × task, in practice), so later episodes of
  that object start from it even after the sequences that read it moved on.
- **Sampling per sequence**: one :class:`~._decode.AnswerDecoder` per request (llama.cpp's sampler
  chain, a grammar sampler checked against the drawn token first, log-probabilities from the raw
  logits). With an answer plan (**jump-forward**, :mod:`._jump`) the decoder returns the chosen
  token and the forced span after it; the engine evaluates them in the sequence's next pass, as
  it reads a prompt chunk, with an output row at the last (every one with log-probabilities).
  Answer chunks go into a pass before prompt chunks.
- **Thread-safe front.** :meth:`BatchEngine.submit` returns a :class:`~concurrent.futures.Future`;
  one worker thread owns the context and runs the decode loop (continuous batching: requests
  join and leave between forward passes). ctypes releases the GIL during ``llama_decode``, so
  the episodes' own Python work overlaps it.

**Determinism.** With a fixed seed, the same requests submitted in the same order to a fresh
engine give the same answers (a test). A sequence's logits do depend, within llama.cpp's
rounding, on what else shares its forward passes: the batch is split into micro-batches per
stream, a matrix product of one row runs other kernels than one of several (logits off by up to
~0.6), and where a sequence's cells lie changes the order of the attention sums. So episodes
played concurrently from threads — whose requests meet in passes as the threads' timing decides —
do not reproduce bit for bit, and the batched path is an option, not the default of any preset.
(An earlier version padded every single-output pass with a token of a scratch sequence, to keep
a batch's kernels: it doubled the cost of decoding one sequence — a k = 1 step took 2.9–3.4 s
against 1.6–1.7 s sequential — for a property the layout breaks anyway.) At temperature 0 the batched path picks the
sequential path's action in nearly every step (``tests/llm/test_batch_engine.py`` prints the
agreement). Flash attention is off: its f16 accumulation moves log-probabilities by up to ~0.1.
"""

from __future__ import annotations

import atexit
import logging
import threading
import time
from collections import deque
from collections.abc import Sequence
from concurrent.futures import Future
from dataclasses import dataclass, field
from typing import Any

from causalplan.errors import BackendError

from ._decode import AnswerDecoder, Job
from ._llama import common_prefix, new_context

__all__ = ["BatchEngine", "Completion", "Job"]

log = logging.getLogger("causalplan.llm")

#: A shared prefix shorter than this is not worth pinning in a sequence of its own.
MIN_PIN_TOKENS = 64


@dataclass(frozen=True)
class Completion:
    """What a job produced."""

    tokens: tuple[int, ...]
    text: str
    prompt_tokens: int
    cached_prompt_tokens: int
    finish_reason: str
    token_logprobs: tuple[float, ...] | None
    latency_s: float


@dataclass
class _Slot:
    seq: int
    pinned: bool = False
    tokens: list[int] = field(default_factory=list)  # the tokens held in the KV cache, by position
    job: Job | None = None
    future: Future[Completion] | None = None
    todo: list[int] = field(default_factory=list)  # prompt or answer tokens still to evaluate
    out_from: int = 0  # todo[out_from:] are output rows (the last only, unless log-probabilities are asked)
    answering: bool = False  # todo is a chosen token and the forced span after it, not a prompt
    dec: AnswerDecoder | None = None
    reused: int = 0
    started: float = 0.0
    last_used: float = 0.0

    @property
    def busy(self) -> bool:
        return self.job is not None


class BatchEngine:
    """Decodes many requests together in one llama.cpp context (see the module docstring).

    ``llama`` is a loaded ``llama_cpp.Llama`` whose model (weights, vocabulary) the engine
    shares; the engine makes a context of its own with ``slots`` generating sequences and
    ``pins`` pinned prefixes in a unified KV cache of ``n_ctx_total`` cells. ``n_ctx_seq``
    bounds one request (prompt + answer), as ``n_ctx`` does on the sequential path.
    """

    def __init__(
        self,
        llama: Any,
        *,
        slots: int,
        n_threads: int,
        n_ctx_seq: int,
        n_ctx_total: int | None = None,
        pins: int | None = None,
        n_batch: int = 512,
        flash_attn: bool = False,
        unified: bool = False,
    ):
        import llama_cpp

        self._lib = llama_cpp
        self.llama = llama
        self.model = llama._model
        self.vocab = self.model.vocab
        self.n_vocab = int(llama_cpp.llama_vocab_n_tokens(self.vocab))
        self.slots_n = max(1, int(slots))
        default_pins = min(8, max(2, self.slots_n // 2)) if unified else 2
        self.pins_n = max(1, int(pins if pins is not None else default_pins))
        self.n_ctx_seq = int(n_ctx_seq)
        n_seq_max = self.slots_n + self.pins_n
        if unified:  # one pool: a request's own cells beside the shared prefixes
            self.n_ctx_total = int(n_ctx_total or (self.n_ctx_seq + (self.slots_n - 1) * max(1024, self.n_ctx_seq // 4)))
        else:  # one stream per sequence, each big enough for a whole request
            self.n_ctx_total = int(n_ctx_total or self.n_ctx_seq * n_seq_max)
        self.n_batch = int(n_batch)
        self.n_threads = int(n_threads)
        self.unified = unified
        ctx = new_context(
            llama, n_ctx=self.n_ctx_total, n_batch=self.n_batch, n_seq_max=n_seq_max, n_threads=self.n_threads,
            unified=unified, flash_attn=flash_attn, what="batched llama.cpp",
        )
        self.ctx = ctx
        if not unified:  # llama.cpp gives each stream n_ctx / n_seq_max cells
            self.n_ctx_seq = min(self.n_ctx_seq, int(llama_cpp.llama_n_ctx_seq(ctx)))
        self.mem = llama_cpp.llama_get_memory(ctx)
        self.batch = llama_cpp.llama_batch_init(self.n_batch, 0, 1)
        self.slots = [_Slot(seq=i) for i in range(self.slots_n)]
        self.pinned = [_Slot(seq=self.slots_n + i, pinned=True) for i in range(self.pins_n)]
        self._queue: deque[tuple[Job, Future[Completion], float]] = deque()
        self._cv = threading.Condition()
        self._closed = False
        self._grammar_templates: dict[tuple[str, str], Any] = {}
        # counters (read by benchmarks)
        self.passes = 0
        self.tokens_evaluated = 0
        self.tokens_generated = 0
        self.grammar_resamples = 0
        self.tokens_forced = 0  # answer tokens a plan forced (jump-forward): appended without sampling
        self._thread = threading.Thread(target=self._run, name="causalplan-llm-batch", daemon=True)
        self._thread.start()
        atexit.register(self.close)

    # ----- the front -------------------------------------------------------------------------
    def submit(self, job: Job) -> Future[Completion]:
        """Queue a job; the future resolves to its :class:`Completion` (or a BackendError)."""
        fut: Future[Completion] = Future()
        if len(job.prompt) == 0:
            fut.set_exception(BackendError("empty prompt"))
            return fut
        if len(job.prompt) >= self.n_ctx_seq:
            fut.set_exception(
                BackendError(
                    f"Requested tokens ({len(job.prompt)}) exceed context window of {self.n_ctx_seq}; pass a larger n_ctx"
                )
            )
            return fut
        with self._cv:
            if self._closed:
                fut.set_exception(BackendError("the batched llama.cpp engine is closed"))
                return fut
            self._queue.append((job, fut, time.perf_counter()))
            self._cv.notify()
        return fut

    def generate_many(self, jobs: Sequence[Job]) -> list[Completion]:
        """Decode the jobs together; their completions in order."""
        futures = [self.submit(j) for j in jobs]
        return [f.result() for f in futures]

    def close(self) -> None:
        with self._cv:
            if self._closed:
                return
            self._closed = True
            self._cv.notify_all()
        self._thread.join(timeout=30)
        if self._thread.is_alive():  # pragma: no cover - a decode that never returns
            return
        for slot in self.slots:
            self._free_samplers(slot)
        for g in self._grammar_templates.values():
            self._lib.llama_sampler_free(g)
        self._grammar_templates.clear()
        self._lib.llama_batch_free(self.batch)
        self._lib.llama_free(self.ctx)
        self.ctx = None

    # ----- the worker ------------------------------------------------------------------------
    def _run(self) -> None:
        while True:
            with self._cv:
                while not self._closed and not self._queue and not any(s.busy for s in self.slots):
                    self._cv.wait()
                if self._closed:
                    pending = list(self._queue)
                    self._queue.clear()
                    break
                admit: list[tuple[Job, Future[Completion], float]] = []
                waiting: list[tuple[Job, Future[Completion], float]] = []
                free = [s for s in self.slots if not s.busy]
                while self._queue and len(admit) < len(free):
                    item = self._queue.popleft()
                    ahead = [a[0].prompt for a in admit]
                    (waiting if self._should_wait(item[0].prompt, ahead) else admit).append(item)
                self._queue.extendleft(reversed(waiting))
            try:
                for job, fut, t0 in admit:
                    if fut.set_running_or_notify_cancel():
                        self._admit(job, fut, t0)
                self._step()
            except Exception as exc:  # a failed decode: fail every running job, keep serving
                log.warning("batched decode failed: %s", exc)
                for s in self.slots:
                    if s.busy:
                        self._finish(s, error=exc)
                self._reset_all()
        for s in self.slots:
            if s.busy:
                self._finish(s, error=BackendError("the batched llama.cpp engine was closed"))
        for _, fut, _ in pending:
            fut.set_exception(BackendError("the batched llama.cpp engine was closed"))

    def _should_wait(self, prompt: Sequence[int], ahead: Sequence[Sequence[int]] = ()) -> bool:
        """Whether a prompt should wait for a sequence still reading a prompt that shares more
        with it, or for a prompt admitted ahead of it (then it copies that prefix instead of
        evaluating it a second time)."""
        have = max((common_prefix(s.tokens, prompt) for s in [*self.slots, *self.pinned] if s.tokens), default=0)
        planned = [s.tokens + s.todo for s in self.slots if s.busy and s.todo]
        return any(common_prefix(p, prompt) >= have + MIN_PIN_TOKENS for p in [*planned, *ahead])

    def _admit(self, job: Job, fut: Future[Completion], t0: float) -> None:
        prompt = list(job.prompt)
        free = [s for s in self.slots if not s.busy]
        # the free sequence sharing the most with the prompt (least recently used on ties)
        target = max(free, key=lambda s: (common_prefix(s.tokens, prompt), -s.last_used))
        own = common_prefix(target.tokens, prompt)
        best, source = own, None
        for s in [*self.pinned, *self.slots]:
            if s is target or not s.tokens:
                continue
            n = common_prefix(s.tokens, prompt)
            if n > best:
                best, source = n, s
        seq = target.seq
        if source is not None:
            self._copy(source, target, best)
            target.tokens = prompt[:best]
            if not source.pinned and best >= MIN_PIN_TOKENS:
                self._pin(source, best)
        else:
            self._lib.llama_memory_seq_rm(self.mem, seq, own, -1)
            del target.tokens[own:]
        reused = len(target.tokens)
        if reused >= len(prompt):  # the whole prompt is cached: replay its last token for the logits
            reused = len(prompt) - 1
            self._lib.llama_memory_seq_rm(self.mem, seq, reused, -1)
            del target.tokens[reused:]
        target.job = job
        target.future = fut
        target.reused = reused
        target.started = t0
        target.last_used = time.perf_counter()
        self._free_samplers(target)
        dec = target.dec = AnswerDecoder(
            self._lib, self.model, job, self._grammar_template(job.grammar) if job.grammar is not None else None,
            self._tokenize, id(self.model),
        )
        head = dec.start()
        if dec.finish_reason:  # a plan of one answer: nothing to evaluate
            self._finish(target)
            return
        target.todo = prompt[reused:] + head
        target.out_from = len(prompt) - reused - 1 if dec.all_rows else len(target.todo) - 1
        target.answering = False

    def _pin(self, source: _Slot, n: int) -> None:
        """Keep ``source.tokens[:n]`` in a pinned sequence (reuse a pin it extends, else the LRU one)."""
        prefix = source.tokens[:n]
        for p in self.pinned:
            if p.tokens and common_prefix(p.tokens, prefix) >= n:
                p.last_used = time.perf_counter()
                return  # already pinned (or a longer one)
        extends = [p for p in self.pinned if p.tokens and common_prefix(p.tokens, prefix) == len(p.tokens)]
        empty = [p for p in self.pinned if not p.tokens]
        pin = (extends or empty or sorted(self.pinned, key=lambda p: p.last_used))[0]
        self._copy(source, pin, n)
        pin.tokens = list(prefix)
        pin.last_used = time.perf_counter()

    def _copy(self, source: _Slot, target: _Slot, n: int) -> None:
        """Make ``target``'s cache the first ``n`` tokens of ``source``'s."""
        lib = self._lib
        lib.llama_memory_seq_rm(self.mem, target.seq, -1, -1)
        if self.unified:  # the cells are shared: only tagged with the target's id too
            lib.llama_memory_seq_cp(self.mem, source.seq, target.seq, 0, n)
        else:  # one stream per sequence: llama.cpp copies whole streams, then trim
            lib.llama_memory_seq_cp(self.mem, source.seq, target.seq, -1, -1)
            lib.llama_memory_seq_rm(self.mem, target.seq, n, -1)

    # ----- samplers ----------------------------------------------------------------------------
    def _grammar_template(self, grammar: Any) -> Any:
        key = (grammar._grammar, grammar._root)
        if key not in self._grammar_templates:
            g = self._lib.llama_sampler_init_grammar(self.vocab, grammar._grammar.encode("utf-8"), grammar._root.encode("utf-8"))
            if not g:
                raise BackendError("llama.cpp could not compile the answer grammar")
            self._grammar_templates[key] = g
        return self._grammar_templates[key]

    def _tokenize(self, text: bytes) -> list[int]:
        return list(self.llama.tokenize(text, add_bos=False, special=False))

    def _free_samplers(self, slot: _Slot) -> None:
        if slot.dec is not None:
            self.grammar_resamples += slot.dec.grammar_resamples
            if slot.dec.state is not None:
                self.tokens_forced += slot.dec.state.forced_count
            slot.dec.close()
            slot.dec = None

    # ----- one forward pass ---------------------------------------------------------------------
    def _step(self) -> None:
        lib = self._lib
        n = 0
        outputs: list[tuple[_Slot, int]] = []
        budget = self.n_batch
        running = [s for s in self.slots if s.busy and s.todo]
        answers = [s for s in running if s.answering]  # a chosen token and its forced span each
        prompts = sorted((s for s in running if not s.answering), key=lambda s: s.started)  # oldest first
        for s in [*answers, *prompts]:
            if n >= budget:
                break
            take = min(len(s.todo), budget - n)
            for k in range(take):
                out = k >= s.out_from
                self._put(n, s.todo[k], len(s.tokens), s.seq, out)
                s.tokens.append(s.todo[k])
                if out:
                    outputs.append((s, n))
                n += 1
            del s.todo[:take]
            s.out_from = max(0, s.out_from - take)
        if n == 0:
            return
        self.batch.n_tokens = n
        ret = lib.llama_decode(self.ctx, self.batch)
        if ret == 1 and self._evict():
            ret = lib.llama_decode(self.ctx, self.batch)
        if ret != 0:
            raise BackendError(
                f"llama_decode returned {ret} (KV cache of {self.n_ctx_total} cells full?); "
                "pass a larger batch_ctx or fewer parallel"
            )
        self.passes += 1
        self.tokens_evaluated += n
        for s, idx in outputs:
            self._after_output(s, idx)

    def _put(self, i: int, token: int, pos: int, seq: int, logits: bool) -> None:
        b = self.batch
        b.token[i] = token
        b.pos[i] = pos
        b.n_seq_id[i] = 1
        b.seq_id[i][0] = seq
        b.logits[i] = 1 if logits else 0

    def _after_output(self, s: _Slot, idx: int) -> None:
        dec = s.dec
        if dec is None or s.job is None:  # finished by an earlier row of this pass
            return
        nxt = dec.feed(self.ctx, idx)
        if nxt is None:  # a forced token's log-probability
            return
        if not nxt:
            self._finish(s)
            return
        if len(s.tokens) + len(nxt) >= self.n_ctx_seq:
            dec.finish_reason = "length"
            self._finish(s)
            return
        s.todo = nxt
        s.out_from = 0 if dec.all_rows else len(nxt) - 1
        s.answering = True

    def _finish(self, s: _Slot, *, error: BaseException | None = None) -> None:
        job, fut, dec = s.job, s.future, s.dec
        s.job = None
        s.future = None
        s.todo = []
        s.answering = False
        s.last_used = time.perf_counter()
        if dec is not None:
            self.tokens_generated += len(dec.out)
        result = None
        if error is None and fut is not None and job is not None and dec is not None:
            result = Completion(
                tokens=tuple(dec.out),
                text=dec.text(),
                prompt_tokens=len(job.prompt),
                cached_prompt_tokens=s.reused,
                finish_reason=dec.finish_reason or "stop",
                token_logprobs=tuple(dec.logprobs) if job.logprobs else None,
                latency_s=time.perf_counter() - s.started,
            )
        self._free_samplers(s)
        if fut is None or job is None:
            return
        if error is not None or result is None:
            err = error or BackendError("batched decode failed")
            fut.set_exception(err if isinstance(err, BackendError) else BackendError(f"batched decode failed: {err}"))
            return
        fut.set_result(result)

    def _evict(self) -> bool:
        """Free KV cells: the least recently used pin, else the idle sequences' caches."""
        pins = sorted((p for p in self.pinned if p.tokens), key=lambda p: p.last_used)
        if pins:
            self._lib.llama_memory_seq_rm(self.mem, pins[0].seq, -1, -1)
            pins[0].tokens = []
            return True
        idle = [s for s in self.slots if not s.busy and s.tokens]
        for s in idle:
            self._lib.llama_memory_seq_rm(self.mem, s.seq, -1, -1)
            s.tokens = []
        return bool(idle)

    def _reset_all(self) -> None:
        self._lib.llama_memory_clear(self.mem, True)
        for s in [*self.slots, *self.pinned]:
            s.tokens = []

    def stats(self) -> dict[str, int]:
        return {
            "passes": self.passes,
            "tokens_evaluated": self.tokens_evaluated,
            "tokens_generated": self.tokens_generated,
            "grammar_resamples": self.grammar_resamples,
            "tokens_forced": self.tokens_forced,
        }
