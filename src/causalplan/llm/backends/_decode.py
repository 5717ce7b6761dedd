"""One answer's token choices over llama.cpp's logits (the embedded backend's decoding, :func:`decode_alone`).

An :class:`AnswerDecoder` is fed the logits rows a forward pass produced for its sequence and says
which tokens to evaluate next:

- **sampling** with llama.cpp's samplers, the chain of ``Llama.generate`` (greedy at temperature 0,
  else top-k 40, typical 1, top-p 0.95, min-p 0.05, temperature, seeded dist). A grammar is a
  grammar sampler beside the chain: as in llama.cpp's own server, a token is first drawn without
  the grammar and checked against it; only if the grammar rejects it is it drawn again from the
  grammar-masked distribution — the same token at temperature 0, the same distribution otherwise
  (up to where top-k/top-p cut), and the grammar is applied to one token instead of the whole
  vocabulary on most steps;
- **jump-forward** (a job with an :class:`~._jump.AnswerPlan`): the tokens the plan forces are
  appended without sampling and returned with the chosen token before them, to be evaluated in one
  pass; where the plan's trie branches the model chooses among the branches' tokens only (greedy,
  or the chain applied to just those tokens); the answer ends with its trie;
- **log-probabilities** of the answer's tokens come from the raw logits (log-softmax over the
  vocabulary, before the grammar masks it), as ``create_chat_completion(logprobs=True)`` reports
  them; a forced token's from the row of the position before it, so with ``logprobs`` every
  position of a forced span is an output row (:attr:`AnswerDecoder.all_rows`).
"""

from __future__ import annotations

import ctypes
import math
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

from causalplan.errors import BackendError

from ._jump import AnswerPlan, PlanState
from ._llama import common_prefix
from ._prefix import MIN_FRESH, PrefixStates


@dataclass(frozen=True)
class Job:
    """One completion to decode: prompt token ids and how to sample."""

    prompt: tuple[int, ...]
    max_tokens: int
    temperature: float = 0.0
    seed: int = 0
    grammar: Any = None  # a llama_cpp.LlamaGrammar, or None for a free answer
    logprobs: bool = False
    stop: tuple[bytes, ...] = ()
    top_k: int = 40
    top_p: float = 0.95
    min_p: float = 0.05
    typical_p: float = 1.0
    plan: AnswerPlan | None = None  # jump-forward over the answer's forced tokens (grammar: the plan's)


def token_piece(lib: Any, vocab: Any, token: int) -> bytes:
    """The bytes of one token (``LlamaModel.token_to_piece`` returns its whole 32-byte buffer, NULs included)."""
    size = 64
    while True:
        buf = ctypes.create_string_buffer(size)
        n = int(lib.llama_token_to_piece(vocab, token, buf, size, 0, False))
        if n >= 0:
            return buf.raw[:n]
        size = -n


def log_softmax_at(row: Any, token: int) -> float:
    """log p(token) under the logits ``row`` (float64 log-sum-exp)."""
    r = np.asarray(row, dtype=np.float64)
    top = float(r.max())
    return float(r[token]) - (top + math.log(float(np.exp(r - top).sum())))


class AnswerDecoder:
    """Chooses one job's answer tokens (see the module docstring).

    ``grammar_template`` is a compiled llama.cpp grammar sampler (cloned here) or None;
    ``model`` the ``LlamaModel`` (token pieces); ``tokenize`` turns bytes into tokens canonically
    (the plan's tries); ``vocab_key`` names the vocabulary the tries are memoised under.
    """

    def __init__(
        self, lib: Any, model: Any, job: Job, grammar_template: Any, tokenize: Callable[[bytes], list[int]], vocab_key: int
    ):
        self.lib = lib
        self.model = model
        self.vocab = model.vocab
        self.n_vocab = int(lib.llama_vocab_n_tokens(self.vocab))
        self.job = job
        self.state = PlanState(job.plan, vocab_key, tokenize) if job.plan is not None else None
        self.all_rows = bool(job.logprobs)
        self.out: list[int] = []
        self.logprobs: list[float] = []
        self.finish_reason: str | None = None
        self.cut_stop = False
        self.sampled = 0  # tokens the model chose (the rest were forced)
        self._expect: deque[int] = deque()  # forced tokens whose log-probabilities the next rows give
        self._finish_after_rows = False
        self._text_tail = b""
        self._pieces: dict[int, bytes] = {}
        self.chain_free = self._chain(job.seed)
        self.chain_grammar = self._chain(job.seed ^ 0x5BD1E995, grammar_template) if grammar_template is not None else None
        self.grammar_resamples = 0
        self._one = lib.llama_token_data()
        self._one_arr = lib.llama_token_data_array(data=ctypes.pointer(self._one), size=1, selected=-1, sorted=False)

    # ----- samplers ---------------------------------------------------------------------------
    def _chain(self, seed: int, grammar_template: Any = None) -> Any:
        lib, job = self.lib, self.job
        chain = lib.llama_sampler_chain_init(lib.llama_sampler_chain_default_params())
        if grammar_template is not None:
            lib.llama_sampler_chain_add(chain, lib.llama_sampler_clone(grammar_template))
        if job.temperature <= 0.0:
            lib.llama_sampler_chain_add(chain, lib.llama_sampler_init_greedy())
        else:
            lib.llama_sampler_chain_add(chain, lib.llama_sampler_init_top_k(job.top_k))
            lib.llama_sampler_chain_add(chain, lib.llama_sampler_init_typical(job.typical_p, 1))
            lib.llama_sampler_chain_add(chain, lib.llama_sampler_init_top_p(job.top_p, 1))
            lib.llama_sampler_chain_add(chain, lib.llama_sampler_init_min_p(job.min_p, 1))
            lib.llama_sampler_chain_add(chain, lib.llama_sampler_init_temp(job.temperature))
            lib.llama_sampler_chain_add(chain, lib.llama_sampler_init_dist(seed & 0xFFFFFFFF))
        return chain

    def close(self) -> None:
        for name in ("chain_free", "chain_grammar"):
            chain = getattr(self, name)
            if chain is not None:
                self.lib.llama_sampler_free(chain)
                setattr(self, name, None)

    # ----- the protocol ---------------------------------------------------------------------------
    def start(self) -> list[int]:
        """The tokens to append after the prompt before the first choice: the forced head of the answer
        (none without a plan). They count as answer tokens. The caller evaluates the prompt's tail and
        these, with output rows from the prompt's last token on if :attr:`all_rows` (else the last
        only), and feeds the rows — unless :attr:`finish_reason` is already set (a plan of one answer)."""
        if self.state is None:
            return []
        in_grammar = self.state.in_grammar
        forced = self.state.forced()
        self._append(forced, forced=True, grammar=in_grammar)
        if self.state.done:  # a plan with one answer: nothing to choose
            return self._finish_forced(forced)
        return forced

    def feed(self, ctx: Any, idx: int) -> list[int] | None:
        """The logits row ``idx`` of ``ctx`` (the next output row of this sequence, in position order).

        Returns None when the row only gave a forced token's log-probability; ``[]`` when the answer
        is finished (:attr:`finish_reason`); else the tokens to evaluate next, the chosen one first.
        """
        lib = self.lib
        row = np.ctypeslib.as_array(lib.llama_get_logits_ith(ctx, idx), shape=(self.n_vocab,))
        if self._expect:
            self.logprobs.append(log_softmax_at(row, self._expect.popleft()))
            if not self._expect and self._finish_after_rows:
                self.finish_reason = "stop"
                return []
            return None
        state = self.state
        in_grammar = state is not None and state.in_grammar
        token = self._choose(ctx, idx, row)
        self.sampled += 1
        if lib.llama_vocab_is_eog(self.vocab, token):
            self.finish_reason = "stop"
            return []
        if self.job.logprobs:
            self.logprobs.append(log_softmax_at(row, token))
        if state is not None and state.trie is not None and in_grammar and self.chain_grammar is not None:
            lib.llama_sampler_accept(self.chain_grammar, token)  # a choice in the head: the grammar follows
        piece = self._piece(token)
        if state is not None:
            state.push(token, piece)
        self._append([token], forced=False, grammar=False)
        forced: list[int] = []
        if state is not None and not self.finish_reason:
            in_grammar = state.in_grammar
            forced = state.forced()
            self._append(forced, forced=True, grammar=in_grammar)
        if self.finish_reason:  # a stop string or the token limit
            return []
        if state is not None and state.done:
            return self._finish_forced([token, *forced])
        return [token, *forced]

    def _finish_forced(self, span: list[int]) -> list[int]:
        """The answer is complete: done now, or (logprobs) after the rows that give its last forced
        tokens' log-probabilities — ``span`` but its last token evaluated."""
        if self._expect:  # (at the start, span[:-1] may be empty: the prompt's last row gives the first)
            self._finish_after_rows = True
            return span[:-1]
        self._expect.clear()
        self.finish_reason = self.finish_reason or "stop"
        return []

    def _append(self, tokens: list[int], *, forced: bool, grammar: bool) -> None:
        job = self.job
        for tok in tokens:
            if self.finish_reason:
                return
            self.out.append(tok)
            if forced:
                if grammar and self.chain_grammar is not None:
                    self.lib.llama_sampler_accept(self.chain_grammar, tok)
                if job.logprobs:
                    self._expect.append(tok)
            if job.stop:
                self._text_tail = (self._text_tail + self._piece(tok))[-64:]
                if any(x in self._text_tail for x in job.stop):
                    self.finish_reason, self.cut_stop = "stop", True
                    self._expect.clear()
                    return
            if len(self.out) >= job.max_tokens:
                self.finish_reason = "length"
                self._expect.clear()
                return

    def _piece(self, token: int) -> bytes:
        piece = self._pieces.get(token)
        if piece is None:
            piece = self._pieces[token] = token_piece(self.lib, self.vocab, token)
        return piece

    # ----- choosing a token ---------------------------------------------------------------------------
    def _choose(self, ctx: Any, idx: int, logits: Any) -> int:
        choices = self.state.choices() if self.state is not None else None
        if choices is not None:
            if len(choices) == 1:
                return choices[0]
            if self.job.temperature <= 0.0:
                return choices[int(np.argmax(logits[choices]))]
            return self._sample_among(choices, logits)
        return self._sample(ctx, idx, logits)

    def _sample_among(self, choices: list[int], logits: Any) -> int:
        """The sampler chain (without the grammar) over just ``choices``."""
        lib = self.lib
        n = len(choices)
        data = (lib.llama_token_data * n)()
        for i, tok in enumerate(choices):
            data[i].id = tok
            data[i].logit = float(logits[tok])
            data[i].p = 0.0
        arr = lib.llama_token_data_array(data=data, size=n, selected=-1, sorted=False)
        lib.llama_sampler_apply(self.chain_free, ctypes.byref(arr))
        token = int(data[arr.selected].id)
        lib.llama_sampler_accept(self.chain_free, token)
        return token

    def _sample(self, ctx: Any, idx: int, logits: Any) -> int:
        lib = self.lib
        if self.job.temperature <= 0.0:
            token = int(np.argmax(logits))
        else:
            token = int(lib.llama_sampler_sample(self.chain_free, ctx, idx))
        if self.chain_grammar is not None:
            grammar = lib.llama_sampler_chain_get(self.chain_grammar, 0)
            self._one.id = token
            self._one.logit = float(logits[token])
            self._one.p = 0.0
            self._one_arr.size = 1
            self._one_arr.selected = -1
            self._one_arr.sorted = False
            lib.llama_sampler_apply(grammar, ctypes.byref(self._one_arr))
            if math.isinf(self._one.logit) and self._one.logit < 0:
                self.grammar_resamples += 1
                token = int(lib.llama_sampler_sample(self.chain_grammar, ctx, idx))  # also accepts it
            else:
                lib.llama_sampler_accept(self.chain_grammar, token)
        return token

    def text(self) -> str:
        """The answer's text (cut before a stop string that ended it)."""
        raw = self.model.detokenize(self.out, special=False)
        if self.cut_stop:
            for x in self.job.stop:
                if x in raw:
                    raw = raw[: raw.index(x)]
        return str(raw.decode("utf-8", errors="ignore"))


def decode_alone(
    lib: Any, llama: Any, job: Job, grammar_template: Any, states: PrefixStates | None = None
) -> tuple[AnswerDecoder, int, int]:
    """Decode ``job`` on ``llama``'s own context (the sequential path): the prefix its KV cache shares
    with the prompt is kept (``Llama.generate``'s reuse), or the prompt's state is loaded from
    ``states`` (:mod:`._prefix`) when that shares more, and ``llama.input_ids`` / ``n_tokens`` are kept
    in step with the cache. Returns the finished decoder, the prompt tokens reused, and the forward
    passes run. The caller holds the lock of ``llama``."""
    ctx = llama._ctx.ctx
    mem = lib.llama_get_memory(ctx)
    prompt = list(job.prompt)
    n_ctx = int(llama.n_ctx())

    def held() -> int:  # the prompt's tokens the context holds (one less: the last is evaluated for its logits)
        return min(common_prefix(llama.input_ids[: llama.n_tokens].tolist(), prompt), len(prompt) - 1)

    keep = held()
    if states is not None and len(prompt) - 1 - keep >= MIN_FRESH:
        states.load(lib, llama, prompt)
        keep = held()  # loaded, or refused by llama.cpp (the context was cleared then: nothing is held)
    fresh = len(prompt) - keep
    lib.llama_memory_seq_rm(mem, -1, keep, -1)
    llama.n_tokens = keep
    llama._requires_eval = True  # the logits are no longer those of the held tokens' last
    dec = AnswerDecoder(lib, llama._model, job, grammar_template, _tokenizer(llama), id(llama._model))
    head = dec.start()
    if dec.finish_reason:
        return dec, keep, 0
    todo = prompt[keep:] + head
    out_from = len(prompt) - keep - 1 if dec.all_rows else len(todo) - 1
    n_batch = int(llama.n_batch)
    batch = lib.llama_batch_init(n_batch, 0, 1)
    passes = 0
    try:
        while todo:
            if llama.n_tokens + len(todo) > n_ctx:
                dec.finish_reason = dec.finish_reason or "length"
                break
            nxt: list[int] | None = None
            for start in range(0, len(todo), n_batch):
                chunk = todo[start : start + n_batch]
                outs = []
                for i, tok in enumerate(chunk):
                    batch.token[i] = tok
                    batch.pos[i] = llama.n_tokens + i
                    batch.n_seq_id[i] = 1
                    batch.seq_id[i][0] = 0
                    out = start + i >= out_from
                    batch.logits[i] = 1 if out else 0
                    if out:
                        outs.append(i)
                batch.n_tokens = len(chunk)
                ret = lib.llama_decode(ctx, batch)
                if ret != 0:
                    raise BackendError(f"llama_decode returned {ret} ({n_ctx} KV cells); pass a larger n_ctx")
                passes += 1
                llama.input_ids[llama.n_tokens : llama.n_tokens + len(chunk)] = chunk
                llama.n_tokens += len(chunk)
                for i in outs:
                    r = dec.feed(ctx, i)
                    if r is not None:
                        nxt = r
            if not nxt:  # finished (or, defensively, nothing asked)
                if dec.finish_reason is None:
                    dec.finish_reason = "stop"
                break
            todo = nxt
            out_from = 0 if dec.all_rows else len(todo) - 1
    finally:
        lib.llama_batch_free(batch)
    if states is not None and fresh >= MIN_FRESH:
        states.save(lib, llama, prompt)
    return dec, keep, passes


def _tokenizer(llama: Any) -> Callable[[bytes], list[int]]:
    def tokenize(text: bytes) -> list[int]:
        return list(llama.tokenize(text, add_bos=False, special=False))

    return tokenize
