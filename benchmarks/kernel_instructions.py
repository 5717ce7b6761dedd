"""Instructions a one-token pass costs per sequence, alone and 8 in one pass: batching's gain, whatever the load.

    .venv/bin/python benchmarks/kernel_instructions.py [--weights shipped,q8_0] [--batch 8] [--kv 300] [--passes 16]

Wall and CPU time on a shared machine move with the load; instruction counts do not. This runs itself
under valgrind's callgrind (``valgrind`` must be on the PATH) once per weight layout: ``--batch`` KV
streams each hold the same ``--kv`` prompt tokens, then ``--passes`` one-token passes of one sequence and
``--passes`` passes of all ``--batch`` sequences are counted apart (the counters are zeroed after the
prompt and dumped after each part, ``callgrind_control``). Printed per layout: instructions per token
for 1 and for ``--batch`` sequences a pass, and their ratio — what batching saves on a one-token pass
(the answer's reasoning tokens; ``batch_ceiling.py`` measures whole planning steps). 1 llama.cpp
thread. Slow: callgrind runs the model ~50× slower (minutes per layout on a quiet core).
"""

from __future__ import annotations

import argparse
import os
import re
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path


def count(args: argparse.Namespace) -> None:
    """The measured part (run under callgrind)."""
    import llama_cpp as lc

    from causalplan.llm.backends._llama import new_context
    from causalplan.llm.backends.embedded import EmbeddedBackend

    llama = EmbeddedBackend(n_threads=1, weights=args.weights).llama()
    ctx = new_context(llama, n_ctx=1024 * args.batch, n_batch=512, n_seq_max=args.batch, n_threads=1, unified=False)
    mem, batch = lc.llama_get_memory(ctx), lc.llama_batch_init(512, 0, 1)

    def decode(items: list[tuple[int, int, int, bool]]) -> None:
        for i, (token, pos, seq, out) in enumerate(items):
            batch.token[i], batch.pos[i], batch.n_seq_id[i], batch.logits[i] = token, pos, 1, int(out)
            batch.seq_id[i][0] = seq
        batch.n_tokens = len(items)
        if lc.llama_decode(ctx, batch) != 0:
            raise RuntimeError("llama_decode failed")

    tokens = list(llama.tokenize(b"The lamp does not light; which part should be tried next? " * 40, add_bos=True))[: args.kv]
    decode([(t, i, 0, i == len(tokens) - 1) for i, t in enumerate(tokens)])
    for s in range(1, args.batch):
        lc.llama_memory_seq_cp(mem, 0, s, -1, -1)
    pos = dict.fromkeys(range(args.batch), len(tokens))

    def control(flag: str) -> None:
        subprocess.run(["callgrind_control", flag, str(os.getpid())], capture_output=True, check=False)

    for seqs in ([0], list(range(args.batch))):
        control("-z")
        for _ in range(args.passes):
            decode([(tokens[-1], pos[s], s, True) for s in seqs])
            for s in seqs:
                pos[s] += 1
        control("-d")


def total(path: Path) -> int:
    """The instructions a callgrind dump counted (its ``summary:`` line)."""
    m = re.search(rb"^summary:\s*(\d+)", path.read_bytes(), flags=re.M)
    if m is None:
        raise RuntimeError(f"no instruction total in {path}")
    return int(m.group(1))


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--weights", default="shipped,q8_0")
    ap.add_argument("--batch", type=int, default=8)
    ap.add_argument("--kv", type=int, default=300, help="prompt tokens in each stream")
    ap.add_argument("--passes", type=int, default=16, help="one-token passes counted per part")
    ap.add_argument("--count", action="store_true", help=argparse.SUPPRESS)  # the part run under callgrind
    args = ap.parse_args(argv)
    if args.count:
        count(args)
        return 0
    if min(args.batch, args.kv, args.passes) < 1 or args.batch > 64 or args.kv > 900:
        print("error: --batch 1..64, --kv 1..900 and --passes ≥ 1", file=sys.stderr)
        return 2
    if not shutil.which("valgrind") or not shutil.which("callgrind_control"):
        print("error: valgrind (with callgrind_control) is not on the PATH", file=sys.stderr)
        return 2
    print(f"one-token passes, {args.kv} tokens in each KV stream, 1 thread, {args.passes} passes a part (callgrind)")
    for weights in args.weights.split(","):
        with tempfile.TemporaryDirectory(prefix="causalplan-cg-") as tmp:
            out = Path(tmp) / "cg.out"
            cmd = ["valgrind", "--tool=callgrind", f"--callgrind-out-file={out}", sys.executable, __file__, "--count",
                   "--weights", weights, "--batch", str(args.batch), "--kv", str(args.kv), "--passes", str(args.passes)]
            proc = subprocess.run(cmd, capture_output=True, text=True, check=False)
            if proc.returncode != 0:
                last = proc.stderr.strip().splitlines()[-1:]
                print(f"error: the counted run failed ({proc.returncode}): {last}", file=sys.stderr)
                return 1
            one, many = total(Path(f"{out}.1")) / args.passes, total(Path(f"{out}.2")) / (args.passes * args.batch)
        print(f"  weights {weights}: {one / 1e6:6.1f} M instructions a token alone, {many / 1e6:6.1f} M with "
              f"{args.batch} sequences a pass: {one / many:.2f}× fewer", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
