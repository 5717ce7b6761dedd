"""The most batching could save: the sequential path's own forward passes, replayed alone and 8 at once.

    .venv/bin/python benchmarks/batch_ceiling.py [--episodes 8] [--steps 3] [--threads 1] [--weights shipped,q8_0]
        [--rounds 2] [--requests N] [--only sequential,batched] [--json FILE]

Batching N concurrent episodes can only pay by putting their forward passes together, so the
weights are read once for N sequences. Its best case is N episodes whose every pass lines up:
the same number of tokens each, one micro-batch per pass, no waiting and no Python around it.
This measures that best case directly:

1. **capture** — ``llm_server_peer.py``'s requests (``--episodes`` × ``--steps``, schema-constrained,
   temperature 0) go through the embedded backend's sequential path (jump-forward, the default),
   once to warm the kept prompt states, then again while every ``llama_decode`` call is recorded
   (its tokens, positions and output rows) with the KV state held before the request's first pass;
2. **sequential replay** — each request's passes on a one-sequence context (as the ``Llama``'s own),
   from that state: what the sequential path spends in llama.cpp;
3. **ideal batched replay** — the same passes with ``--batch`` copies of the request in a KV stream
   each (the state copied to every stream), every pass carrying all copies' tokens in one micro-batch:
   the least ``--batch`` perfectly aligned episodes could spend in llama.cpp, per episode.

Both replays run the same llama.cpp calls on the same cells; they alternate request by request
(paired, the order swapped each time) so load changes both. Printed per weight layout: CPU-s and
wall seconds per step for each replay, their ratio (the ceiling of batching's gain in CPU per step:
on cores both ways keep busy, also of its gain in steps/s), and how the work divides between
one-token passes (where batching can help) and longer ones (prompt tails, jump-forward spans,
already a batch). ``--only`` runs one replay (e.g. under ``valgrind --tool=callgrind
--toggle-collect=llama_decode``, which counts instructions whatever the load); ``--requests`` replays
only the first N requests; ``--plan FILE`` keeps the capture in a file (written the first time, read
after), so a run under callgrind replays without capturing.
"""

from __future__ import annotations

import argparse
import ctypes
import json
import os
import pickle
import struct
import sys
import time
from pathlib import Path
from typing import Any

sys.path.insert(0, str(Path(__file__).resolve().parent))

from _machine import load_average
from causalplan.llm.backends._llama import new_context
from causalplan.llm.backends._weights import LAYOUTS
from causalplan.llm.backends.embedded import EmbeddedBackend
from llm_server_peer import episodes

Pass = tuple[list[int], list[int], list[bool]]  # tokens, positions, output rows


def capture(weights: str, threads: int, n_episodes: int, steps: int) -> tuple[Any, list[tuple[bytes, list[Pass]]]]:
    """The ``Llama`` and, per request, its KV state before its first pass and its passes."""
    import llama_cpp as lc

    backend = EmbeddedBackend(n_threads=threads, jump_forward=True, weights=weights)
    requests = [r for _, reqs in episodes(n_episodes, steps) for r in reqs]
    llama = backend.llama()

    def fresh() -> None:
        llama.reset()
        lc.llama_memory_clear(lc.llama_get_memory(llama._ctx.ctx), True)

    fresh()
    for r in requests:  # warm-up: the kept prompt states exist, as when the benchmark has run before
        backend.generate(r)
    fresh()
    plan: list[tuple[bytes, list[Pass]]] = []
    real = lc.llama_decode
    current: dict[str, Any] = {}

    def recorded(ctx: Any, batch: Any) -> int:
        if "state" not in current:
            size = int(lc.llama_state_seq_get_size(ctx, 0))
            buf = (ctypes.c_ubyte * max(1, size))()
            got = int(lc.llama_state_seq_get_data(ctx, buf, size, 0)) if size > 0 else 0
            current["state"] = bytes(memoryview(buf)[:got])
        n = int(batch.n_tokens)
        current["passes"].append(([int(batch.token[i]) for i in range(n)], [int(batch.pos[i]) for i in range(n)],
                                  [bool(batch.logits[i]) for i in range(n)]))
        return int(real(ctx, batch))

    lc.llama_decode = recorded
    try:
        for r in requests:
            current.clear()
            current["passes"] = []
            backend.generate(r)
            if current["passes"]:
                plan.append((current["state"], current["passes"]))
    finally:
        lc.llama_decode = real
    return llama, plan


class Replay:
    """A context of ``copies`` KV streams that replays captured passes, every copy in each pass."""

    def __init__(self, llama: Any, copies: int, threads: int, n_ctx_seq: int = 4096, n_batch: int = 512):
        import llama_cpp as lc

        self.lc, self.copies, self.n_batch = lc, copies, n_batch
        self.ctx = new_context(llama, n_ctx=n_ctx_seq * copies, n_batch=n_batch, n_seq_max=copies, n_threads=threads,
                               unified=False)
        self.mem = lc.llama_get_memory(self.ctx)
        self.batch = lc.llama_batch_init(n_batch, 0, 1)

    def load(self, state: bytes) -> None:
        """Put a captured one-stream state in stream 0, and copy it to the others."""
        lc = self.lc
        lc.llama_memory_clear(self.mem, True)
        if state and self.copies > 1:  # the header names the streams (after 8 bytes); the other streams hold no cells
            state = state[:8] + struct.pack("<I", self.copies) + state[12:] + b"\0\0\0\0" * (self.copies - 1)
        if state:
            buf = (ctypes.c_ubyte * len(state)).from_buffer_copy(state)
            if int(lc.llama_state_seq_set_data(self.ctx, buf, len(state), 0)) != len(state):
                raise RuntimeError("llama.cpp refused a captured state")
            for s in range(1, self.copies):
                lc.llama_memory_seq_cp(self.mem, 0, s, -1, -1)

    def run(self, passes: list[Pass]) -> tuple[float, float, float]:
        """CPU and wall seconds of the passes (every thread of this process), and the CPU of the one-token ones."""
        lc, b = self.lc, self.batch
        cpu = wall = single = 0.0
        for tokens, pos, out in passes:
            per = max(1, self.n_batch // len(tokens))  # copies a micro-batch holds whole
            for first in range(0, self.copies, per):
                group = range(first, min(self.copies, first + per))
                for start in range(0, len(tokens), self.n_batch):  # a prompt longer than a micro-batch: in chunks
                    chunk = range(start, min(len(tokens), start + self.n_batch))
                    n = 0
                    for s in group:
                        for i in chunk:
                            b.token[n], b.pos[n], b.n_seq_id[n], b.logits[n] = tokens[i], pos[i], 1, int(out[i])
                            b.seq_id[n][0] = s
                            n += 1
                    b.n_tokens = n
                    c0, w0 = time.process_time(), time.perf_counter()
                    if lc.llama_decode(self.ctx, b) != 0:
                        raise RuntimeError("llama_decode failed in the replay")
                    dc = time.process_time() - c0
                    cpu += dc
                    wall += time.perf_counter() - w0
                    if len(tokens) == 1:
                        single += dc
        return cpu, wall, single

    def close(self) -> None:
        self.lc.llama_batch_free(self.batch)
        self.lc.llama_free(self.ctx)


def measure(weights: str, args: argparse.Namespace) -> dict[str, Any]:
    if args.plan and Path(f"{args.plan}.{weights}").is_file():  # a saved capture: no decoding before the replays
        backend = EmbeddedBackend(n_threads=args.threads, weights=weights)
        llama = backend.llama()
        plan = pickle.loads(Path(f"{args.plan}.{weights}").read_bytes())
    else:
        llama, plan = capture(weights, args.threads, args.episodes, args.steps)
        if args.plan:
            Path(f"{args.plan}.{weights}").write_bytes(pickle.dumps(plan))
    if args.requests:
        plan = plan[: args.requests]
    ways = args.only.split(",")
    replays = {"sequential": Replay(llama, 1, args.threads), "batched": Replay(llama, args.batch, args.threads)}
    totals = {w: [0.0, 0.0, 0.0] for w in ways}
    load0 = os.getloadavg()[0]
    t0 = time.perf_counter()
    for rnd in range(args.rounds):
        for i, (state, passes) in enumerate(plan):
            order = ways if (i + rnd) % 2 == 0 else list(reversed(ways))
            for w in order:
                replays[w].load(state)
                cpu, wall, single = replays[w].run(passes)
                per = 1 if w == "sequential" else args.batch
                totals[w][0] += cpu / per
                totals[w][1] += wall / per
                totals[w][2] += single / per
    for r in replays.values():
        r.close()
    steps = len(plan) * args.rounds
    tokens = sum(len(t) for _, passes in plan for t, _, _ in passes)
    ones = sum(len(t) == 1 for _, passes in plan for t, _, _ in passes)
    row: dict[str, Any] = {"weights": weights, "steps": steps, "tokens_per_step": tokens / len(plan),
                           "passes_per_step": sum(len(p) for _, p in plan) / len(plan),
                           "one_token_passes_per_step": ones / len(plan), "load": [load0, os.getloadavg()[0]],
                           "seconds": time.perf_counter() - t0}
    print(f"weights {weights}: {len(plan)} requests × {args.rounds} round(s), {row['tokens_per_step']:.0f} tokens and "
          f"{row['passes_per_step']:.1f} passes a step ({row['one_token_passes_per_step']:.1f} of one token); "
          f"load {load0:.2f} → {os.getloadavg()[0]:.2f}")
    for w in ways:
        cpu, wall, single = (x / steps for x in totals[w])
        row[w] = {"cpu_s_per_step": cpu, "wall_s_per_step": wall, "one_token_cpu_s_per_step": single}
        label = "sequential replay" if w == "sequential" else f"ideal batched replay ({args.batch} at once)"
        print(f"  {label:<36} {cpu:6.3f} CPU-s/step  {wall:6.3f} s/step  (one-token passes {single:6.3f} CPU-s, "
              f"longer passes {cpu - single:6.3f})", flush=True)
    if len(ways) == 2:
        s, b = row["sequential"], row["batched"]
        row["ceiling_cpu"] = s["cpu_s_per_step"] / b["cpu_s_per_step"]
        row["ceiling_one_token"] = s["one_token_cpu_s_per_step"] / max(1e-9, b["one_token_cpu_s_per_step"])
        longer = [x["cpu_s_per_step"] - x["one_token_cpu_s_per_step"] for x in (s, b)]
        row["ceiling_longer"] = longer[0] / max(1e-9, longer[1])
        print(f"  ceiling of batching: {row['ceiling_cpu']:.2f}× less CPU a step (one-token passes "
              f"{row['ceiling_one_token']:.2f}×, longer passes {row['ceiling_longer']:.2f}×)")
    return row


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--episodes", type=int, default=8)
    ap.add_argument("--steps", type=int, default=3)
    ap.add_argument("--threads", type=int, default=1, help="llama.cpp threads of every replay")
    ap.add_argument("--batch", type=int, default=8, help="copies decoded together in the ideal batched replay")
    ap.add_argument("--weights", default="shipped,q8_0", help=f"weight layouts, comma-separated ({', '.join(LAYOUTS)})")
    ap.add_argument("--rounds", type=int, default=2)
    ap.add_argument("--requests", type=int, default=None, help="replay only the first N captured requests")
    ap.add_argument("--only", default="sequential,batched", help="the replays to run: sequential, batched or both")
    ap.add_argument("--plan", default=None,
                    help="keep the capture in PLAN.<weights> (written if missing, else read: replays without decoding first)")
    ap.add_argument("--json", default=None)
    args = ap.parse_args(argv)
    layouts = args.weights.split(",")
    ways = args.only.split(",")
    if any(w not in LAYOUTS for w in layouts):
        print(f"error: --weights {args.weights}: allowed are {', '.join(LAYOUTS)}", file=sys.stderr)
        return 2
    if not ways or any(w not in ("sequential", "batched") for w in ways) or len(set(ways)) != len(ways):
        print(f"error: --only {args.only}: allowed are sequential, batched or both", file=sys.stderr)
        return 2
    if min(args.episodes, args.steps, args.threads, args.batch, args.rounds) < 1 or (args.requests or 1) < 1:
        print("error: --episodes, --steps, --threads, --batch, --rounds and --requests must be at least 1", file=sys.stderr)
        return 2
    print(f"{args.episodes} episodes × {args.steps} steps, {args.threads} llama.cpp thread(s); {load_average()}", flush=True)
    rows = [measure(w, args) for w in layouts]
    print(f"uptime at the end: {load_average()}")
    if args.json:
        Path(args.json).write_text(json.dumps({"rows": rows, "args": vars(args)}, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
