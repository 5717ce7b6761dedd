"""The embedded model's planning steps against llama.cpp's own server, on the same requests.

    .venv/bin/python benchmarks/llm_server_peer.py [--episodes 8] [--steps 3] [--threads 2]
        [--server PATH] [--only sequential,server] [--weights shipped,q8_0] [--json FILE]

The same captured requests — ``--episodes`` planning episodes (wall lamp and flashlight, assembly
and troubleshooting, in turn) × ``--steps`` steps each, step k's prompt after the episode's first k
actions failed, schema-constrained answers at temperature 0 — are played through

- **sequential**: the embedded backend, one request after another (what a worker process of the
  local executor does), with ``jump_forward: false`` and with the default ``jump_forward: true``,
  once per ``--weights`` layout (the backend option ``weights``; default the shipped file);
- **server**: ``llama-server`` (llama.cpp's C++ HTTP server, built by
  ``scripts/build_llama_server.sh`` from the sources llama-cpp-python vendors) started on
  127.0.0.1 with ``--parallel N`` (N = episodes) and the same threads, through the
  OpenAI-compatible backend, one thread per episode. Skipped, with the reason, when the binary is
  not there.

Printed per way: wall seconds, steps/s, completion tokens/s, and CPU seconds per step — of this
process for the embedded ways, of the server process plus this one for the server — and at the end
each way's steps/s and CPU-s/step as ratios to the default way (sequential, jump-forward, the first
layout), all from this one run. Answers are checked to parse; how many name a valid action is
printed. The machine's load (``uptime``) is printed before and after: on a shared machine wall
figures move with it, CPU seconds less so.

The embedded backend had a batched engine (``batch: true``) until it was removed; its last figures
on these requests, and why batching cannot win on this CPU (``batch_ceiling.py``), are in
docs/decisions.md.
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import socket
import subprocess
import sys
import tempfile
import threading
import time
import urllib.request
from collections.abc import Callable
from pathlib import Path
from typing import Any

from causalplan import assembly_problem, load_object, troubleshooting_problem
from causalplan.llm.backends._weights import LAYOUTS
from causalplan.llm.backends.base import GenerationSettings, LLMRequest, LLMResponse
from causalplan.llm.backends.embedded import EmbeddedBackend, default_model_path
from causalplan.llm.parsing import answer_schema, parse_answer
from causalplan.llm.prompts import HistoryEntry, build_messages

sys.path.insert(0, str(Path(__file__).resolve().parent))  # _machine, beside this file
from _machine import load_average


def episodes(n: int, steps: int) -> list[tuple[Any, list[LLMRequest]]]:
    """``n`` episodes' requests: step k's prompt after the episode's first k actions failed."""
    lamp, light = load_object("wall_lamp"), load_object("flashlight")
    kinds = [
        lambda i: assembly_problem(lamp),
        lambda i: troubleshooting_problem(lamp, lamp.faults[i % len(lamp.faults)]),
        lambda i: assembly_problem(light),
        lambda i: troubleshooting_problem(light, light.faults[i % len(light.faults)]),
    ]
    out = []
    for e in range(n):
        problem = kinds[e % len(kinds)](e // len(kinds))
        actions = [problem.action_for(a) for a in problem.attributes]
        shift = e // len(kinds)  # episodes of the same kind fail other actions first
        actions = actions[shift:] + actions[:shift]
        schema = answer_schema(problem)
        reqs = []
        for k in range(steps):
            history = [HistoryEntry(str(a), False) for a in actions[:k]]
            settings = GenerationSettings(temperature=0.0, response_schema=schema, seed=e * 100 + k)
            messages = build_messages(problem.object, problem.task, history)
            reqs.append(LLMRequest(messages=messages, settings=settings, sample_index=e, step=k))
        out.append((problem, reqs))
    return out


def play(eps: list[tuple[Any, list[LLMRequest]]], generate: Callable[[LLMRequest], LLMResponse], threaded: bool
         ) -> tuple[float, list[list[LLMResponse]]]:
    """Wall seconds and the responses, the episodes one after another or one thread each."""
    results: list[list[LLMResponse]] = [[] for _ in eps]
    errors: list[BaseException] = []

    def run(i: int) -> None:
        try:
            for r in eps[i][1]:
                results[i].append(generate(r))
        except BaseException as exc:  # reported after the join
            errors.append(exc)

    t = time.perf_counter()
    if threaded:
        threads = [threading.Thread(target=run, args=(i,)) for i in range(len(eps))]
        for th in threads:
            th.start()
        for th in threads:
            th.join()
    else:
        for i in range(len(eps)):
            run(i)
    wall = time.perf_counter() - t
    if errors:
        raise errors[0]
    return wall, results


def summary(name: str, eps: list[tuple[Any, list[LLMRequest]]], wall: float, cpu: float,
            results: list[list[LLMResponse]]) -> dict[str, Any]:
    steps = sum(len(r) for r in results)
    tokens = sum(x.completion_tokens for r in results for x in r)
    valid = sum(
        parse_answer(x.text, problem).failure in ("ok-new", "repeat")
        for (problem, _), r in zip(eps, results, strict=True) for x in r
    )
    row = {"way": name, "steps": steps, "wall_s": wall, "steps_per_s": steps / wall, "completion_tokens": tokens,
           "tokens_per_s": tokens / wall, "cpu_s_per_step": cpu / steps, "valid_answers": valid,
           "actions": [[str(parse_answer(x.text, problem).action) for x in r]
                       for (problem, _), r in zip(eps, results, strict=True)]}
    print(f"  {name:<34} {wall:7.1f} s  {row['steps_per_s']:5.3f} steps/s  {row['tokens_per_s']:6.1f} tok/s  "
          f"{row['cpu_s_per_step']:5.2f} CPU-s/step  ({tokens / steps:.0f} tokens/answer, {valid}/{steps} valid)",
          flush=True)
    return row


def run_embedded(eps: list[tuple[Any, list[LLMRequest]]], threads: int, jump: bool, weights: str = "shipped"
                 ) -> dict[str, Any]:
    import llama_cpp

    backend = EmbeddedBackend(n_threads=threads, jump_forward=jump, weights=weights)
    llama = backend.llama()  # loaded before the clock starts, its cache emptied
    llama.reset()
    llama_cpp.llama_memory_clear(llama_cpp.llama_get_memory(llama._ctx.ctx), True)
    cpu = time.process_time()
    wall, results = play(eps, backend.generate, threaded=False)
    cpu = time.process_time() - cpu
    name = f"sequential, {'jump-forward' if jump else 'jump_forward false'}"
    name += f", weights {weights}" if weights != "shipped" else ""
    row = summary(name, eps, wall, cpu, results)
    row["load_after"] = os.getloadavg()[0]
    return row


def find_server(explicit: str | None) -> tuple[Path | None, str]:
    """The llama-server binary (``--server``, else where the build script puts it), or the reason it is missing."""
    if explicit:
        p = Path(explicit)
        return (p, "") if p.is_file() and os.access(p, os.X_OK) else (None, f"{p} is not an executable file")
    try:
        import llama_cpp

        version = str(llama_cpp.__version__)
    except ImportError:
        return None, "llama-cpp-python is not installed"
    cache = Path(os.environ.get("CAUSALPLAN_CACHE_DIR") or Path.home() / ".cache" / "causalplan")
    p = cache / "llama-server" / version / "llama-server"
    if p.is_file():
        return p, ""
    found = shutil.which("llama-server")
    if found:
        return Path(found), ""
    return None, f"no llama-server at {p}; build it with: bash scripts/build_llama_server.sh (10-20 min on 2 cores)"


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def proc_cpu_s(pid: int) -> float:
    """User + system CPU seconds of a process (/proc/PID/stat)."""
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def run_server(eps: list[tuple[Any, list[LLMRequest]]], threads: int, binary: Path, n_ctx: int) -> dict[str, Any]:
    from causalplan.llm.backends.openai_compat import OpenAICompatBackend

    port = free_port()
    parallel = len(eps)
    cmd = [str(binary), "-m", str(default_model_path()), "--host", "127.0.0.1", "--port", str(port),
           "--parallel", str(parallel), "-c", str(n_ctx * parallel), "-t", str(threads), "-tb", str(threads),
           "--no-webui", "-fa", "off"]
    log = tempfile.NamedTemporaryFile("w+", prefix="llama-server-", suffix=".log", delete=False)
    print(f"  starting {' '.join(cmd)} (log {log.name})", flush=True)
    proc = subprocess.Popen(cmd, stdout=log, stderr=subprocess.STDOUT, start_new_session=True)
    try:
        deadline = time.monotonic() + 120
        while True:
            if proc.poll() is not None:
                raise RuntimeError(f"llama-server exited with {proc.returncode}; see {log.name}")
            try:
                with urllib.request.urlopen(f"http://127.0.0.1:{port}/health", timeout=2) as r:
                    if r.status == 200:
                        break
            except OSError:
                pass
            if time.monotonic() > deadline:
                raise RuntimeError(f"llama-server not ready within 120 s; see {log.name}")
            time.sleep(0.5)
        backend = OpenAICompatBackend("smollm2", base_url=f"http://127.0.0.1:{port}/v1", timeout_s=300)
        cpu0, own0 = proc_cpu_s(proc.pid), time.process_time()
        wall, results = play(eps, backend.generate, threaded=True)
        cpu = proc_cpu_s(proc.pid) - cpu0 + time.process_time() - own0
        formats = {x.response_format for r in results for x in r}
        row = summary(f"llama-server --parallel {parallel}", eps, wall, cpu, results)
        row["response_formats"] = sorted(formats)
        print(f"    (response_format used: {', '.join(sorted(formats))}; CPU = server + this client)")
        return row
    finally:
        proc.terminate()
        try:
            proc.wait(timeout=30)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait(timeout=30)
        log.close()


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--episodes", type=int, default=8)
    ap.add_argument("--steps", type=int, default=3)
    ap.add_argument("--threads", type=int, default=2, help="llama.cpp threads, the same for every way")
    ap.add_argument("--server", default=None, help="the llama-server binary (default: where the build script puts it)")
    ap.add_argument("--only", default="sequential,server")
    ap.add_argument("--n-ctx", type=int, default=4096, help="context cells per sequence")
    ap.add_argument("--weights", default="shipped", help="weight layouts of the embedded ways, comma-separated")
    ap.add_argument("--json", default=None)
    args = ap.parse_args(argv)
    if args.episodes < 1 or args.steps < 1 or args.threads < 1:
        print("error: --episodes, --steps and --threads must be at least 1", file=sys.stderr)
        return 2
    ways = set(args.only.split(","))
    unknown = ways - {"sequential", "server"}
    if unknown:
        extra = " (the batched engine was removed: docs/decisions.md)" if "batched" in unknown else ""
        print(f"error: --only {','.join(sorted(unknown))}: allowed are sequential, server{extra}", file=sys.stderr)
        return 2
    layouts = args.weights.split(",")
    if any(w not in LAYOUTS for w in layouts):
        print(f"error: --weights {args.weights}: allowed are {', '.join(LAYOUTS)}", file=sys.stderr)
        return 2
    eps = episodes(args.episodes, args.steps)
    print(f"{args.episodes} episodes × {args.steps} steps, constrained, temperature 0, {args.threads} llama.cpp thread(s); "
          f"uptime: {load_average()}", flush=True)
    rows = []
    if "sequential" in ways:
        rows += [run_embedded(eps, args.threads, jump, w) for w in layouts for jump in (True, False)]
    if "server" in ways:
        binary, why = find_server(args.server)
        if binary is None:
            print(f"  llama-server: skipped — {why}")
            rows.append({"way": "llama-server", "skipped": why})
        else:
            rows.append(run_server(eps, args.threads, binary, args.n_ctx))
    done = [r for r in rows if "skipped" not in r]
    if done:
        base = done[0]  # the default way when sequential ran (jump-forward, the first layout)
        print(f"against {base['way']} ({base['steps_per_s']:.3f} steps/s, {base['cpu_s_per_step']:.2f} CPU-s/step), "
              "steps/s and CPU-s/step:")
        for r in done[1:]:
            print(f"  {r['way']:<40} {r['steps_per_s'] / base['steps_per_s']:5.2f}× steps/s  "
                  f"{r['cpu_s_per_step'] / base['cpu_s_per_step']:5.2f}× CPU-s/step")
    print(f"uptime at the end: {load_average()}")
    if args.json:
        with open(args.json, "w") as f:
            json.dump({"rows": rows, "args": vars(args), "uptime": load_average()}, f, indent=2)
    return 0


if __name__ == "__main__":
    sys.exit(main())
