"""`causalplan serve` under load, as a hostile or simply busy set of clients would use it, with figures.

A real server (``python -m causalplan serve --port 0`` in a child process, on 127.0.0.1, a fresh store),
its threads and resident memory read from ``/proc/PID/status`` every 50 ms, its stderr kept in a file:

1. **starts**: ``--starts`` Start POSTs at once (the wall lamp; greedy, or with ``--llm-latency S`` llm+hcm
   asking a fake OpenAI-compatible server, tests/llm/fake_server.py, that answers after S seconds —
   a remote LLM: slow, but no work for this machine's CPU), spread over ``--clients``
   client addresses (127.0.0.2, 127.0.0.3, …: every 127.x.y.z is this machine), then every accepted
   start followed to its session's first planned step: the answers by status (303 accepted, 503 busy,
   429 too many starts of one client; with or without ``Retry-After``), the seconds until the last
   first step, the peak of threads and RSS;
2. **idle**: ``--idle`` seconds later, the threads and RSS again (are the sessions given back?);
3. **slowloris**: ``--slow`` connections sending a request's headers one byte a second, and
   ``--slow // 4`` sending their headers at once and then a declared body one byte a second, held for
   at most ``--hold`` seconds: how
   long until the server closed each (the longest, the median, how many were still open), and how long
   a request of a person takes meanwhile (``GET /healthz``);
4. **drops**: ``--drops`` requests whose client disconnects in the middle of the body, and three
   requests naming a session id of 5,000 digits: the statuses, and the bytes and lines of log written.

    .venv/bin/python benchmarks/serve_load.py                             # the figures of the defaults
    .venv/bin/python benchmarks/serve_load.py --server-args="--idle-s 5"  # options of causalplan serve
    .venv/bin/python benchmarks/serve_load.py --only slowloris,drops
    .venv/bin/python benchmarks/serve_load.py --only starts,idle --llm-latency 2
    .venv/bin/python benchmarks/serve_load.py --only starts,idle --llm-latency 2 --in-flight 64 \
        --server-args="--idle-s 10 --queue 1000 --starts-per-client 1000"     # every start taken

Prints the load average beside the figures (the seconds move with the machine's load); exit status 0
(it measures; the tests assert behaviour).
"""

from __future__ import annotations

import argparse
import asyncio
import contextlib
import os
import re
import secrets
import shlex
import socket
import statistics
import subprocess
import sys
import tempfile
import threading
import time
from collections import Counter
from pathlib import Path

import httpx

sys.path.insert(0, str(Path(__file__).resolve().parent))  # _machine, beside this file
from _machine import fake_server_module

FORM = {"object": "wall_lamp", "task": "troubleshooting", "planner": "greedy", "seed": "1"}


class Watch:
    """The server's threads and RSS (MB), sampled every 50 ms in a thread: the peaks since :meth:`reset`."""

    def __init__(self, pid: int):
        self.pid = pid
        self.peak_threads = 0
        self.peak_rss = 0.0
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()

    def now(self) -> tuple[int, float]:
        text = Path(f"/proc/{self.pid}/status").read_text()
        threads = int(re.search(r"^Threads:\s+(\d+)", text, re.M).group(1))  # type: ignore[union-attr]
        rss = int(re.search(r"^VmRSS:\s+(\d+)", text, re.M).group(1)) / 1024  # type: ignore[union-attr]
        return threads, rss

    def reset(self) -> None:
        self.peak_threads, self.peak_rss = self.now()

    def _run(self) -> None:
        while not self._stop.wait(0.05):
            try:
                threads, rss = self.now()
            except (OSError, AttributeError):
                return
            self.peak_threads = max(self.peak_threads, threads)
            self.peak_rss = max(self.peak_rss, rss)

    def stop(self) -> None:
        self._stop.set()


def start_server(store: Path, log: Path, extra: list[str], env: dict[str, str]) -> tuple[subprocess.Popen[bytes], int]:
    cmd = [sys.executable, "-m", "causalplan", "serve", "--port", "0", "--store", str(store), *extra]
    err = log.open("wb")
    proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=err, env={**os.environ, **env})
    deadline = time.monotonic() + 120
    while time.monotonic() < deadline:
        m = re.search(r"open http://127\.0\.0\.1:(\d+)/", log.read_text(errors="replace"))
        if m:
            port = int(m.group(1))
            while time.monotonic() < deadline:  # the line comes before uvicorn listens
                try:
                    if httpx.get(f"http://127.0.0.1:{port}/healthz", timeout=5).text == "ok":
                        return proc, port
                except httpx.HTTPError:
                    time.sleep(0.1)
        if proc.poll() is not None:
            break
        time.sleep(0.1)
    proc.kill()
    raise SystemExit(f"the server did not start: {log.read_text(errors='replace')[-500:]}")


def _client_address(k: int) -> str:
    return f"127.0.{k // 200}.{k % 200 + 2}"


async def _one_start(client: httpx.AsyncClient, form: dict[str, str], done: list[float], t0: float,
                     door: asyncio.Semaphore) -> tuple[int | str, bool]:
    token = secrets.token_urlsafe(18)
    try:
        async with door:
            posted = await client.post("/sessions", data={**form, "start": token}, follow_redirects=False)
    except httpx.HTTPError as exc:  # no answer: the error's name
        return type(exc).__name__, False
    retry = "retry-after" in posted.headers
    if posted.status_code != 303:
        return posted.status_code, retry
    for _ in range(20_000):  # the start, then its first step (the greedy planner: milliseconds of work)
        try:
            state = (await client.get(f"/starts/{token}/state")).json()
        except (httpx.HTTPError, ValueError):
            await asyncio.sleep(0.2)
            continue
        if not state["working"]:
            break
        await asyncio.sleep(0.1)
    target = state.get("next", "")
    if target.startswith("/sessions/"):
        for _ in range(20_000):
            try:
                page = await client.get(target, follow_redirects=False)
            except httpx.HTTPError:
                await asyncio.sleep(0.2)
                continue
            if page.status_code == 200 and 'id="working"' not in page.text:
                break
            await asyncio.sleep(0.1)
    done.append(time.monotonic() - t0)
    return 303, retry


def starts(port: int, n: int, clients: int, watch: Watch, form: dict[str, str], in_flight: int) -> None:
    async def run() -> tuple[list[tuple[int | str, bool]], list[float]]:
        done: list[float] = []
        door = asyncio.Semaphore(in_flight)
        pools = []
        tasks = []
        t0 = time.monotonic()
        for c in range(clients):
            transport = httpx.AsyncHTTPTransport(local_address=_client_address(c),
                                                 limits=httpx.Limits(max_connections=n, max_keepalive_connections=n))
            pools.append(httpx.AsyncClient(transport=transport, base_url=f"http://127.0.0.1:{port}", timeout=600))
        for k in range(n):
            tasks.append(_one_start(pools[k % clients], {**form, "seed": str(k)}, done, t0, door))
        results = await asyncio.gather(*tasks)
        for p in pools:
            await p.aclose()
        return list(results), done

    watch.reset()
    t0 = time.monotonic()
    results, done = asyncio.run(run())
    seconds = time.monotonic() - t0
    codes = Counter(code for code, _ in results)
    retry = Counter(code for code, r in results if r)
    at_once = "at once" if in_flight >= n else f"{in_flight} POSTs at a time"
    print(f"starts: {n} {at_once} ({form['planner']}{' ' + form['llm'] if form.get('llm') else ''}) from {clients} "
          f"client address(es) in {seconds:.1f} s")
    for code, count in sorted(codes.items(), key=str):
        if isinstance(code, str):
            print(f"  no answer ({code}): {count}")
        else:
            print(f"  HTTP {code}: {count}" + (f" ({retry[code]} with Retry-After)" if code != 303 else ""))
    if done:
        print(f"  accepted starts' first steps: the last after {max(done):.1f} s (median {statistics.median(done):.1f} s)")
    threads, rss = watch.now()
    print(f"  server: peak {watch.peak_threads} threads, peak RSS {watch.peak_rss:.0f} MB; "
          f"after: {threads} threads, RSS {rss:.0f} MB")


def idle(seconds: float, port: int, watch: Watch) -> None:
    time.sleep(seconds)
    httpx.get(f"http://127.0.0.1:{port}/healthz", timeout=60)
    time.sleep(1)
    threads, rss = watch.now()
    print(f"idle: {seconds:.0f} s later: {threads} threads, RSS {rss:.0f} MB")


def slowloris(port: int, n: int, hold: float, watch: Watch) -> None:
    """``n`` connections trickling headers, ``n // 4`` trickling a body: seconds until the server closes each."""
    header = b"GET / HTTP/1.1\r\nHost: 127.0.0.1\r\nX-Slow: " + b"a" * 4000
    body_head = (b"POST /sessions HTTP/1.1\r\nHost: 127.0.0.1\r\nContent-Type: application/x-www-form-urlencoded\r\n"
                 b"Content-Length: 100000\r\n\r\nobject=")
    socks: list[tuple[socket.socket, bytes, str]] = []
    for k in range(n + n // 4):
        s = socket.socket()
        s.setblocking(True)
        try:
            s.bind((_client_address(k % 200), 0))
            s.connect(("127.0.0.1", port))
        except OSError as exc:
            print(f"  connection {k}: {exc}")
            s.close()
            break
        if k >= n:
            s.sendall(body_head)  # the headers at once; the body a byte a second
        socks.append((s, header if k < n else b"x" * 4000, "headers" if k < n else "body"))
        s.setblocking(False)
    opened = time.monotonic()
    closed: dict[int, float] = {}
    answers: Counter[str] = Counter()
    sent = [0] * len(socks)
    person: list[float] = []
    watch.reset()
    while len(closed) < len(socks) and time.monotonic() - opened < hold:
        for i, (s, data, _) in enumerate(socks):
            if i in closed:
                continue
            try:
                got = s.recv(4096)
                if got:
                    answers[got.split(b"\r\n", 1)[0].decode(errors="replace")] += 1
                closed[i] = time.monotonic() - opened
                continue
            except BlockingIOError:
                pass
            except OSError:
                closed[i] = time.monotonic() - opened
                continue
            if sent[i] < len(data):
                try:
                    s.send(data[sent[i]:sent[i] + 1])
                    sent[i] += 1
                except BlockingIOError:
                    pass
                except OSError:
                    closed[i] = time.monotonic() - opened
        t = time.monotonic()
        try:
            code = httpx.get(f"http://127.0.0.1:{port}/healthz", timeout=30).status_code
            person.append(time.monotonic() - t)
            answers[f"(a person's GET /healthz: {code})"] += 1
        except httpx.HTTPError:
            answers["(a person's GET /healthz: failed)"] += 1
        time.sleep(max(0.0, 1.0 - (time.monotonic() - t)))
    for s, _, _ in socks:
        s.close()
    for kind in ("headers", "body"):
        times = [closed[i] for i, (_, _, k) in enumerate(socks) if k == kind and i in closed]
        total = sum(1 for _, _, k in socks if k == kind)
        still = total - len(times)
        shown = f"closed after {max(times):.1f} s at most (median {statistics.median(times):.1f} s)" if times else "none closed"
        print(f"slowloris ({kind} one byte a second): {total} connections: {shown}; "
              f"{still} still open after {hold:.0f} s")
    for line, count in sorted(answers.items()):
        print(f"  {count} × {line}")
    if person:
        print(f"  a person's request meanwhile: {max(person):.2f} s at most (median {statistics.median(person):.2f} s)")
    print(f"  server: peak {watch.peak_threads} threads, peak RSS {watch.peak_rss:.0f} MB")


def drops(port: int, n: int, log: Path) -> None:
    before = log.stat().st_size
    lines_before = log.read_text(errors="replace").count("\n")
    body = b"--x\r\nContent-Disposition: form-data; name=\"object\"\r\n\r\nwall_lamp"
    for k in range(n):
        path = "/sessions" if k % 2 == 0 else "/sessions/1/answer"
        with socket.create_connection(("127.0.0.1", port)) as s:
            s.sendall(f"POST {path} HTTP/1.1\r\nHost: 127.0.0.1\r\nContent-Type: multipart/form-data; boundary=x\r\n"
                      f"Content-Length: 100000\r\n\r\n".encode() + body)
            time.sleep(0.002)
    codes: list[str] = []
    digits = "1" * 5000
    for method, path, data in [("GET", f"/sessions/{digits}", None), ("GET", f"/sessions/{digits}/state", None),
                               ("POST", f"/sessions/{digits}/answer", {"answer": "n", "revision": "1"})]:
        try:
            codes.append(str(httpx.request(method, f"http://127.0.0.1:{port}{path}", data=data, timeout=60).status_code))
        except httpx.HTTPError as exc:
            codes.append(type(exc).__name__)
    httpx.get(f"http://127.0.0.1:{port}/healthz", timeout=60)  # the drops are all handled once this is answered
    time.sleep(2)
    text = log.read_text(errors="replace")
    grown = log.stat().st_size - before
    print(f"drops: {n} requests dropped mid-body, then GET, GET …/state, POST …/answer of a {len(digits):,}-digit "
          f"session id ({', '.join(codes)}): {grown:,} bytes, {text.count(chr(10)) - lines_before} lines "
          f"of log, {text.count('Traceback')} tracebacks in the whole log")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--starts", type=int, default=500)
    ap.add_argument("--clients", type=int, default=50, help="client addresses the starts come from")
    ap.add_argument("--in-flight", type=int, default=None, help="Start POSTs sent at a time (default: all at once)")
    ap.add_argument("--idle", type=float, default=20.0, help="seconds to wait after the starts")
    ap.add_argument("--slow", type=int, default=2000, help="slowloris connections (headers; a quarter more: bodies)")
    ap.add_argument("--hold", type=float, default=40.0, help="seconds the slowloris connections are kept trying")
    ap.add_argument("--drops", type=int, default=2000)
    ap.add_argument("--only", default="starts,idle,slowloris,drops")
    ap.add_argument("--server-args", default="", help="more options of causalplan serve (one string)")
    ap.add_argument("--llm-latency", type=float, default=None,
                    help="start llm+hcm sessions against a fake LLM server answering after this many seconds")
    args = ap.parse_args()
    only = set(args.only.split(","))
    with tempfile.TemporaryDirectory(prefix="serve-load-") as tmp, contextlib.ExitStack() as stack:
        log = Path(tmp) / "serve.log"
        form = dict(FORM)
        env = {"CAUSALPLAN_CACHE_DIR": str(Path(tmp) / "cache")}
        if args.llm_latency is not None:
            fake = fake_server_module()
            srv = stack.enter_context(fake.fake_server("ok", latency_s=(args.llm_latency, args.llm_latency),
                                                       lifetime_s=7200, max_requests=10**6))
            env["OPENAI_BASE_URL"] = srv.url
            form.update(planner="llm+hcm", llm="openai:fake")
        proc, port = start_server(Path(tmp) / "assist.sqlite", log, shlex.split(args.server_args), env)
        watch = Watch(proc.pid)
        try:
            threads, rss = watch.now()
            print(f"load average {os.getloadavg()[0]:.1f}; server pid {proc.pid} on port {port}: {threads} threads, "
                  f"RSS {rss:.0f} MB at start")
            if "starts" in only:
                starts(port, args.starts, args.clients, watch, form, args.in_flight or args.starts)
            if "idle" in only:
                idle(args.idle, port, watch)
            if "slowloris" in only:
                slowloris(port, args.slow, args.hold, watch)
            if "drops" in only:
                drops(port, args.drops, log)
            print(f"load average {os.getloadavg()[0]:.1f}")
        finally:
            watch.stop()
            proc.terminate()
            try:
                proc.wait(30)
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait()


if __name__ == "__main__":
    main()
