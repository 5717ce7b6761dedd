"""The fourth hostile probe, with counts by family: readers of user files, what a server sends, look-alike
names, stores, and leases across pid namespaces. Each case prints its outcome; a family line gives how many
held. Exit status 1 when any case did not hold.

    .venv/bin/python benchmarks/hostile_round4.py [--skip-namespaces]

Outcomes: ``one line`` (exit 2, one ``error:`` line, no traceback), ``ran`` (exit 0, the episode played),
``refused`` (the library raised the one-line error), and for the terminal cases whether a raw control
character reached the output.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import os
import shutil
import sqlite3
import subprocess
import sys
import tempfile
import threading
from collections.abc import Callable, Iterator
from pathlib import Path

from typer.testing import CliRunner

from causalplan.cli import app

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(Path(__file__).resolve().parent))  # _machine, beside this file
from _machine import fake_server_module  # noqa: E402

SRC = ROOT / "src"
RUN = ["run", "--object", "wall_lamp", "--task", "troubleshooting", "--fault", "Lightbulb"]
RAW = ("\x1b", "\x07", "\u202e", "\u202c", "\r", "\x08", "\x9b")
HOSTILE = "\x1b[2J\x1b]0;owned\x07 \u202eevil\u202c \r\x08\x9b31m"


def _outcome(args: list[str]) -> tuple[str, str]:
    """(``one line`` | ``ran`` | what else happened, the output). A retried fault's retry lines (one a retry,
    on stderr) come before its one error line, as ``benchmarks/robustness.py`` counts them."""
    result = CliRunner().invoke(app, args)
    out = result.output
    if result.exception is not None and not isinstance(result.exception, SystemExit):
        return f"{type(result.exception).__name__}: {str(result.exception)[:80]}", out
    lines = [line for line in result.stderr.strip().splitlines() if "; retry " not in line]
    if result.exit_code == 2 and len(lines) == 1 and lines[0].startswith("error: ") and "Traceback" not in out:
        return "one line", out
    if result.exit_code == 0:
        return "ran", out
    return f"exit {result.exit_code}, {len(lines)} stderr lines", out


class Family:
    def __init__(self, name: str) -> None:
        self.name, self.held, self.total = name, 0, 0

    def case(self, what: str, outcome: str, held: bool) -> None:
        self.total += 1
        self.held += held
        print(f"  {'ok  ' if held else 'FAIL'} {what}: {outcome}")

    def report(self) -> bool:
        print(f"{self.name}: {self.held}/{self.total} held\n")
        return self.held == self.total


def _sparse(path: Path, head: str, size: int) -> Path:
    path.write_text(head, encoding="utf-8")
    with path.open("r+b") as f:
        f.truncate(size)
    return path


_PEAK = """
import json, sys
from causalplan.objects import Task, load_object
from causalplan.objects.sources import resolve_causal_model
resolve_causal_model(load_object("wall_lamp"), Task.TROUBLESHOOTING, sys.argv[1])
print(next(int(l.split()[1]) for l in open("/proc/self/status") if l.startswith("VmHWM:")) // 1024)
"""


def readers(tmp: Path) -> bool:
    fam = Family("readers of user files")
    gib = _sparse(tmp / "huge.txt", "Cord,Cord\n", 1 << 30)
    many = tmp / "many.txt"
    many.write_text("\n" * 10_001, encoding="utf-8")
    latin = tmp / "latin1.txt"
    latin.write_bytes(b"Cord,Cord\nLightbulb,Lightbulb \xe9\n")
    fifo = tmp / "fifo"
    os.mkfifo(fifo)
    script = _sparse(tmp / "answers.json", '["a"]', 100 << 20)
    greedy = [*RUN, "--planner", "greedy", "--causal-model"]
    cases = [
        ("--causal-model FILE, 1 GiB", [*greedy, str(gib)]),
        ("--causal-model FILE:2, 1 GiB, the line never ends", [*greedy, f"{gib}:2"]),
        ("--causal-model FILE of 10,001 lines", [*greedy, str(many)]),
        ("--causal-model FILE:10001", [*greedy, f"{many}:10001"]),
        ("--causal-model FILE:2, not UTF-8", [*greedy, f"{latin}:2"]),
        ("--causal-model FILE, not UTF-8", [*greedy, str(latin)]),
        ("--causal-model a FIFO", [*greedy, str(fifo)]),
        ("--causal-model /dev/zero", [*greedy, "/dev/zero"]),
        ("--causal-model /dev/zero:1", [*greedy, "/dev/zero:1"]),
        ("--llm scripted:FILE, 100 MiB", [*RUN, "--planner", "llm", "--llm", f"scripted:{script}"]),
        ("--llm scripted:FIFO", [*RUN, "--planner", "llm", "--llm", f"scripted:{fifo}"]),
    ]
    for what, args in cases:
        outcome, _ = _outcome(args)
        fam.case(what, outcome, outcome == "one line")
    outcome, _ = _outcome([*greedy, f"{gib}:1"])
    fam.case("--causal-model FILE:1 of a 1 GiB file", outcome, outcome == "ran")
    peaks = []
    for path in (tmp / "small.txt", _sparse(tmp / "big.txt", "Cord,Cord\n", 300 << 20)):
        if not path.exists():
            path.write_text("Cord,Cord\n", encoding="utf-8")
        proc = subprocess.run([sys.executable, "-c", _PEAK, f"{path}:1"], capture_output=True, text=True,
                              env={**os.environ, "PYTHONPATH": str(SRC)}, timeout=300)
        peaks.append(int(proc.stdout.strip() or -1))
    fam.case("FILE:1 peak memory, 10 B file vs 300 MB file", f"{peaks[0]} MB vs {peaks[1]} MB",
             0 < peaks[1] < peaks[0] + 32)
    return fam.report()


def _answer(reasoning: str, part: str = "Lightbulb", *, escaped: bool = False) -> str:
    value = {"reasoning": reasoning, "next_step": {"action": "Replace", "parts": [part]}}
    return json.dumps(value, ensure_ascii=escaped)


def server(tmp: Path) -> bool:
    fam = Family("what a server sends")
    fake = fake_server_module()
    llm = [*RUN, "--planner", "llm", "--llm", "openai:fake", "--no-cache", "-o", "retries=2"]
    hybrid = [*RUN, "--planner", "llm+hcm", "--llm", "openai:fake", "--no-cache", "-o", "retries=2"]
    bodies: list[tuple[str, str, dict[str, object], str]] = [
        (f"HTTP 200, JSON nested {d:,} deep", "deep-json", {"depth": d}, "one line") for d in (1_000, 10_000, 100_000, 1_000_000)
    ]
    bodies += [("HTTP 500, JSON nested 100,000 deep", "deep-json-500", {}, "one line"),
               ("an answer nesting 100,000 lists", "ok", {"answer": "[" * 100_000 + "]" * 100_000}, "ran")]
    surrogates = [
        ("a lone surrogate in the body's content", _answer("bulb \ud800")),
        ("a lone surrogate in a part, in the body", _answer("x", "Light\udc00bulb")),
        ("an escaped lone surrogate in the answer's part", _answer("x", "Light\ud800bulb", escaped=True)),
        ("an escaped lone surrogate in the answer's action", json.dumps({"next_step": {"action": "Repl\ud800ace",
                                                                                         "parts": ["Lightbulb"]}})),
        ("an escaped lone surrogate in the reasoning", _answer("bulb \udfff", escaped=True)),
        ("a lone surrogate in free text", "Replace the Lightbulb\ud800 now"),
    ]
    bodies += [(f"{w} ({p})", "ok", {"answer": a}, "ran") for w, a in surrogates for p in ("llm", "llm+hcm")]
    for what, mode, kwargs, want in bodies:
        with fake.fake_server(mode, **kwargs) as srv:
            outcome, _ = _outcome([*(hybrid if "llm+hcm" in what else llm), "--base-url", srv.url])
        fam.case(what, outcome, outcome == want)
    terminal = [
        ("an answer with ESC[2J, OSC title, BEL, U+202E, CR, BS, CSI", "ok", {"answer": f"Replace the Lightbulb {HOSTILE}"}),
        ("an HTTP 500 whose message holds them", "server-error", {"error_message": f"busy {HOSTILE}"}),
        ("an HTTP 429 whose message holds them", "rate-limited", {"error_message": f"slow {HOSTILE}", "retry_after": "0"}),
    ]
    for what, mode, kwargs in terminal:
        with fake.fake_server(mode, **kwargs) as srv:
            outcome, out = _outcome([*llm, "--base-url", srv.url])
        raw = [repr(c) for c in RAW if c in out]
        fam.case(what, f"{outcome}; raw controls in the output: {', '.join(raw) or 'none'}",
                 not raw and outcome == ("ran" if mode == "ok" else "one line"))
    return fam.report()


def names(tmp: Path) -> bool:
    from causalplan.errors import ObjectFileError
    from causalplan.objects import list_objects, load_object
    from causalplan.objects.loader import load_object_file

    fam = Family("names")
    lamp = ("name: my_lamp\nfunction: Give light\nparts:\n  {a}: {{function: Hold}}\n  {b}: {{function: Light}}\n"
            "assembly:\n  connections: [[{a}, {b}]]\n  causal_model: [[{a}, {b}]]\ntroubleshooting:\n"
            "  problem: No light\n  faults: [{b}]\n  causal_model: [{b}]\n")

    def load(a: str, b: str) -> str:
        path = tmp / "lamp.yaml"
        path.write_text(lamp.format(a=json.dumps(a), b=json.dumps(b)), encoding="utf-8")
        try:
            load_object_file(path)
        except ObjectFileError as exc:
            return "refused: " + str(exc).split(": ", 2)[-1][:110]
        return "loaded"

    look_alikes = [("Cord", "\u0421ord"), ("Backplate", "\u0412ackplate"), ("Socket", "S\u043ecket"),
                   ("Lightbulb", "Lightbu1b"), ("O_ring", "0_ring"), ("Arm", "Arrn"), ("Plug", "P\u04cfug"),
                   ("Valve", "\u0474alve"), ("Knob", "Kn\u043eb"), ("Pipe", "\u0420ipe"), ("Lever", "\u216Cever"),
                   ("Cap", "\u03f9ap")]
    same = [("Cord", "\uff23\uff4f\uff52\uff44"), ("file", "\ufb01le"), ("Part2", "Part\u00b2"), ("Cord", "\u1d9c\u1d52rd"),
            ("Plug", "PLUG"), ("Stra\u00dfe", "STRASSE")]
    apart = [("Cord", "Card"), ("Lamp_body", "Lamp body"), ("Plug", "Plugs"), ("Bulb", "Bulb_2"), ("Base", "Case"),
             ("Nut", "Bolt")]
    for a, b in look_alikes + same:
        outcome = load(a, b)
        fam.case(f"{a!r} and {b!r}", outcome, outcome.startswith("refused") and repr(a) in outcome)
    for a, b in apart:
        outcome = load(a, b)
        fam.case(f"{a!r} and {b!r} (different names)", outcome, outcome == "loaded")
    for name in list_objects():
        load_object(name)
    fam.case("the seven catalogue objects", "loaded", True)
    return fam.report()


def stores(tmp: Path) -> bool:
    import logging

    import sqlalchemy as sa

    from causalplan.experiments import Store, load_config, run_experiment

    fam = Family("stores")
    config = tmp / "c.yaml"
    config.write_text("name: s\nobjects: [wall_lamp, flashlight]\ntasks: [assembly, troubleshooting]\nruns: 3\n"
                      "seed: 1\nplanners: [{name: greedy}, {name: random}]\n", encoding="utf-8")
    st = Store(tmp / "full.sqlite")
    with st.engine.connect() as conn:
        pages = int(conn.exec_driver_sql("PRAGMA page_count").scalar_one())
    st.engine.dispose()
    sa.event.listen(st.engine, "connect", lambda d, _: d.execute(f"PRAGMA max_page_count={pages + 12}"))
    try:
        run_experiment(load_config(config), st, workers=1, progress=False)
        outcome = "no error"
    except Exception as exc:  # the one-line StoreFullError, or what an older version raised
        one = type(exc).__name__ == "StoreFullError" and "\n" not in str(exc)
        outcome = ("refused: " if one else f"{type(exc).__name__}: ") + str(exc)[:90].replace("\n", " ")
    stored = st.count("s")
    st.close()
    with sqlite3.connect(tmp / "full.sqlite") as db:
        intact = db.execute("PRAGMA integrity_check").fetchone()[0]
    fam.case("a store that fills up mid-run", f"{outcome}…; {stored} episodes kept, integrity {intact}",
             outcome.startswith("refused") and intact == "ok" and stored > 0)
    rerun = run_experiment(load_config(config), tmp / "full.sqlite", workers=1, progress=False)
    fam.case("the rerun with space", f"{rerun.played} played, {rerun.skipped} kept", rerun.skipped == stored)
    if os.geteuid() == 0 and shutil.which("unshare"):
        disk = tmp / "disk"
        disk.mkdir()
        sh = (f"mount -t tmpfs -o size=1m tmpfs {disk} && {sys.executable} -m causalplan experiment run {config} "
              f"--store {disk}/s.sqlite --workers 1 --no-progress")
        proc = subprocess.run(["unshare", "-m", "sh", "-c", sh], capture_output=True, text=True, timeout=600,
                              env={**os.environ, "PYTHONPATH": str(SRC)})
        lines = proc.stderr.strip().splitlines()
        fam.case("a real 1 MiB tmpfs filling up (experiment run)", f"exit {proc.returncode}: {lines[-1][:100] if lines else ''}",
                 proc.returncode == 2 and len(lines) == 1 and "is full" in lines[0])
    path = tmp / "newer.sqlite"
    run_experiment(load_config(config), path, workers=1, progress=False, limit=2)
    with sqlite3.connect(path) as db:
        db.execute("INSERT INTO migrations VALUES ('m042_future', 'x')")
        db.execute("ALTER TABLE episodes RENAME COLUMN reward TO reward_units")
    for args in (["experiment", "run", str(config), "--store", str(path), "--no-progress"], ["status", str(path)],
                 ["report", str(path), "--out", str(tmp / "r")]):
        outcome, out = _outcome(args)
        fam.case(f"a store a newer causalplan wrote: {args[0]} {args[1] if args[0] == 'experiment' else ''}",
                 outcome, outcome == "one line" and "newer causalplan" in out)
    said: list[str] = []
    handler = logging.Handler(logging.WARNING)
    handler.emit = lambda record: said.append(record.getMessage())  # type: ignore[method-assign]
    logger = logging.getLogger("causalplan.experiments")
    logger.addHandler(handler)
    locked = Store(tmp / "locked.sqlite")
    holder = sqlite3.connect(tmp / "locked.sqlite", isolation_level=None)
    holder.execute("BEGIN EXCLUSIVE")
    writer = threading.Thread(target=lambda: locked.register(load_config(config)))
    writer.start()
    for _ in range(450):  # 90 s at most: an older version waited without a word
        if said:
            break
        writer.join(0.2)
    writer.join(3.0)  # retrying, saying nothing more
    holder.execute("COMMIT")
    writer.join()
    logger.removeHandler(handler)
    fam.case("a SQLite store another process holds locked", f"{len(said)} lines: {' | '.join(s[-60:] for s in said)}",
             len(said) == 2 and "until" in said[0] and "is back after" in said[1])
    return fam.report()


@contextlib.contextmanager
def _inner(script: str, *args: str) -> Iterator[subprocess.Popen[str]]:
    proc = subprocess.Popen(["unshare", "-p", "-f", "--mount-proc", sys.executable, "-c", script, *args],
                            stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            env={**os.environ, "PYTHONPATH": str(SRC)})
    try:
        yield proc
    finally:
        if proc.poll() is None:
            proc.communicate("\n", timeout=300)


def namespaces(tmp: Path) -> bool:
    import re

    from causalplan.experiments import Store, load_config
    from causalplan.experiments.grid import expand
    from causalplan.experiments.store import LeaseOwner
    from causalplan.llm.cache import ResponseCache

    fam = Family("leases across pid namespaces (one host name)")
    config = tmp / "c.yaml"
    config.write_text("name: ns\nobjects: [wall_lamp, flashlight, desk_lamp]\ntasks: [assembly, troubleshooting]\n"
                      "runs: 3\nseed: 1\nplanners: [{name: greedy}, {name: random}, {name: oracle}]\n", encoding="utf-8")
    store = str(tmp / "s.sqlite")
    exp = load_config(config)
    keys = [s.key for s in expand(exp)][:4]
    st = Store(store)
    st.register(exp)
    holder = ("import json, sys; from causalplan.experiments import Store; from causalplan.experiments.store import "
              "LeaseOwner; o = LeaseOwner(); g = Store(sys.argv[1]).claim('ns', json.loads(sys.argv[2]), o, n=4); "
              "print(o.pid, len(g.claimed), flush=True); sys.stdin.readline()")
    with _inner(holder, store, json.dumps(keys)) as proc:
        assert proc.stdout is not None
        pid, claimed = proc.stdout.readline().split()
        got = st.claim("ns", keys, LeaseOwner(), n=4, stale_after_s=60)
        fam.case(f"a live run's leases, its pid {pid} here another process", f"{len(got.claimed)} taken of {claimed}",
                 not got.claimed)
        dropped = st.drop_dead_leases("ns", LeaseOwner())
        fam.case("the same, as a run starts", f"{dropped} dropped", dropped == 0)
    ResponseCache(tmp / "c.sqlite").close()
    sender = ("import sys; from causalplan.llm.cache import ResponseCache; "
              "print(ResponseCache(sys.argv[1]).lead('k'), flush=True); sys.stdin.readline()")
    with _inner(sender, str(tmp / "c.sqlite")) as proc:
        assert proc.stdout is not None
        proc.stdout.readline()
        cache = ResponseCache(tmp / "c.sqlite")
        flying = cache._flying("k")
        cache.close()
        fam.case("a request in flight from the other namespace", "waited for" if flying else "taken as lost", flying)
    total = len(expand(exp))
    run = [sys.executable, "-m", "causalplan", "experiment", "run", str(config), "--store", str(tmp / "pair.sqlite"),
           "--workers", "1", "--no-progress"]
    env = {**os.environ, "PYTHONPATH": str(SRC)}
    procs = [subprocess.Popen(c, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env)
             for c in (run, ["unshare", "-p", "-f", "--mount-proc", *run])]
    outs = [p.communicate(timeout=600)[0] for p in procs]
    played = [int(m.group(1)) if (m := re.search(r"(\d+) episodes? played", o)) else -1 for o in outs]
    fam.case("two whole runs, one in its own pid namespace", f"played {played[0]} + {played[1]} for {total}",
             sum(played) == total)
    return fam.report()


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--skip-namespaces", action="store_true", help="Skip the pid-namespace probes (need unshare).")
    args = parser.parse_args()
    ok = True
    with tempfile.TemporaryDirectory(prefix="causalplan-hostile4-") as folder:
        tmp = Path(folder)
        os.environ["CAUSALPLAN_CACHE_DIR"] = str(tmp / "cache")
        probes: list[Callable[[Path], bool]] = [readers, server, names, stores]
        if not args.skip_namespaces:
            probes.append(namespaces)
        for probe in probes:
            sub = tmp / probe.__name__
            sub.mkdir()
            ok &= probe(sub)
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
