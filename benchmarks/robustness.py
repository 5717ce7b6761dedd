"""A probe set of bad input, run as a hostile user would, with counts.

1. bad object files (tests/fixtures/bad_objects/): ``causalplan show FILE`` must exit 2 with one
   line on stderr naming the file and containing the expected fragment;
2. bad experiment configs (tests/fixtures/bad_configs/): ``causalplan experiment run FILE``, likewise,
   and no store is written;
3. bad command lines (the table of tests/cli/test_cli_bad_input.py): exit 2, one line, no traceback;
4. oversized inputs (generated): a 10 MB part function, 420,000 parts, ``runs: 100000000`` —
   refused quickly with a short message (the seconds are printed, never asserted);
5. the fake OpenAI-compatible server's modes (tests/llm/fake_server.py): ``causalplan run --json``
   against each: an answer is a record; a fault is exit 2 with a final ``error:`` line, no record,
   no traceback, and the API key never printed;
6. two concurrent ``causalplan experiment run`` on one store: the grid is finished once, with no
   episode played twice;
7. ``kill -9`` of a run (twice), then a resume: every episode stored once, the workers gone, the
   SQLite file intact;
8. a third round: ``run``'s seeds and episode counts and an in-memory ``experiment run`` store (one
   line each); answers that unpack to 700 MiB (gzip bomb, as a 200 and as a 500, and uncompressed) given
   up at 16 MiB with the client's peak RSS printed; ``beta: logprobs`` against a server without usable
   logprobs (one line naming ``logprobs_fallback``; with it, records whose β is ``fallback``); an upload
   with a lone surrogate in a part name (400, no session, no file left); a label `` =HYPERLINK(…)`` in the
   report's CSV files. (Names with surrogates, bidi controls, zero-width characters and NFC/case
   duplicates are among the bad object files of probe 1.)

    .venv/bin/python benchmarks/robustness.py [--skip-server] [--skip-concurrent]

Exit status 1 when any probe fails.
"""

from __future__ import annotations

import argparse
import importlib.util
import os
import re
import sqlite3
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable
from pathlib import Path
from types import ModuleType

import yaml
from typer.testing import CliRunner

from causalplan.cli import app
from causalplan.experiments import load_config
from causalplan.experiments.grid import expand

ROOT = Path(__file__).resolve().parents[1]
FIXTURES = ROOT / "tests" / "fixtures"
SECRET = "sk-TESTSECRET-robustness-0123456789"


def _module(path: Path) -> ModuleType:
    spec = importlib.util.spec_from_file_location(path.stem, path)
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    sys.modules[path.stem] = module
    spec.loader.exec_module(module)
    return module


def _expected(folder: Path) -> list[tuple[str, str]]:
    rows = (folder / "expected.tsv").read_text(encoding="utf-8").splitlines()
    return [(n, f) for n, f in (r.split("\t") for r in rows if r and not r.startswith("#"))]


def _one_line_error(args: list[str], fragment: str, cwd: Path, *, names: str = "") -> str | None:
    """None when ``causalplan ARGS`` exits 2 with one ``error:`` line holding ``fragment`` (and ``names``);
    else what went wrong."""
    old = Path.cwd()
    os.chdir(cwd)
    try:
        result = CliRunner().invoke(app, args)
    finally:
        os.chdir(old)
    lines = result.stderr.strip().splitlines()
    if result.exception is not None and not isinstance(result.exception, SystemExit):
        return f"{type(result.exception).__name__}: {result.exception}"
    if result.exit_code != 2:
        return f"exit {result.exit_code}"
    if len(lines) != 1 or not lines[0].startswith("error: "):
        return f"{len(lines)} stderr lines"
    if fragment not in lines[0]:
        return f"unexpected message: {lines[0][:200]}"
    if names and names not in lines[0]:
        return f"the message does not name {names}"
    if "Traceback" in result.output:
        return "traceback"
    return None


def _report(title: str, total: int, failures: list[str], what: str = "one-line errors") -> bool:
    print(f"{title}: {total - len(failures)}/{total} {what}")
    for f in failures:
        print(f"  FAIL {f}")
    return not failures


def bad_objects(tmp: Path) -> bool:
    folder = FIXTURES / "bad_objects"
    cases = _expected(folder)
    failures = []
    for name, fragment in cases:
        problem = _one_line_error(["show", str(folder / name)], fragment, tmp, names=str(folder / name))
        if problem:
            failures.append(f"{name}: {problem}")
    return _report("bad object files", len(cases), failures)


def bad_configs(tmp: Path) -> bool:
    folder = FIXTURES / "bad_configs"
    cases = _expected(folder)
    failures = []
    for name, fragment in cases:
        store = tmp / f"{name}.sqlite"
        args = ["experiment", "run", str(folder / name), "--store", str(store), "--workers", "1", "--no-progress"]
        problem = _one_line_error(args, fragment, tmp, names=str(folder / name))
        if problem is None and store.exists():
            problem = "a store was written"
        if problem:
            failures.append(f"{name}: {problem}")
    return _report("bad experiment configs", len(cases), failures)


def bad_command_lines(tmp: Path) -> bool:
    table = _module(ROOT / "tests" / "cli" / "test_cli_bad_input.py")
    failures = []
    for ident, args, fragment in table.CASES:
        folder = tmp / f"cli-{ident}"
        folder.mkdir()
        problem = _one_line_error(table._vector(args, folder), fragment, folder)
        if problem:
            failures.append(f"{ident}: {problem}")
    return _report("bad command lines", len(table.CASES), failures)


GOOD_OBJECT = (FIXTURES / "bad_objects" / "unknown_part_in_connections.yaml").read_text(encoding="utf-8").replace(
    "[Lamp_body, Bulb]", "[Lamp_body, Lightbulb]")


def oversized(tmp: Path) -> bool:
    def huge_function(path: Path) -> list[str]:
        path.write_text(GOOD_OBJECT.replace("Supply electricity", "x" * 10_000_000), encoding="utf-8")
        return ["show", str(path)]

    def many_parts(path: Path) -> list[str]:
        parts = "".join(f"  P{i}: {{function: f}}\n" for i in range(420_000))
        path.write_text(GOOD_OBJECT.replace("parts:\n", "parts:\n" + parts), encoding="utf-8")
        return ["show", str(path)]

    def huge_grid(path: Path) -> list[str]:
        path.write_text(yaml.safe_dump({"objects": ["wall_lamp"], "planners": [{"name": "greedy"}], "runs": 100_000_000}))
        return ["experiment", "run", str(path), "--store", str(tmp / "huge.sqlite")]

    cases: list[tuple[str, Callable[[Path], list[str]], str]] = [
        ("a 10 MB part function", huge_function, "larger than 1 MiB"),
        ("420,000 parts", many_parts, "larger than 1 MiB"),
        ("runs: 100000000", huge_grid, "at most 1,000,000"),
    ]
    failures = []
    for what, make, fragment in cases:
        args = make(tmp / f"{re.sub(r'[^a-z0-9]+', '_', what)}.yaml")
        started = time.perf_counter()
        problem = _one_line_error(args, fragment, tmp)
        print(f"  {what}: refused in {time.perf_counter() - started:.2f} s")
        if problem:
            failures.append(f"{what}: {problem}")
    return _report("oversized inputs", len(cases), failures)


#: Fake-server modes whose answers are usable (a record); every other mode is a fault.
ANSWERING = {
    "ok", "ok-logprobs", "500-then-ok",
    # answers with something wrong that is mended, not refused: nonsense token counts count 0, an echoed
    # key is masked (checked below: never printed), a huge answer is cut; `run` here asks for no
    # log-probabilities, so impossible ones are not read (with beta: logprobs they make the answer malformed)
    "usage-nonsense", "echo-key", "huge-answer", "logprob-positive", "logprob-nan", "logprob-strings",
}
EITHER = {"truncated", "schema-500"}  # a usable answer or a clean error, depending on the planner's handling


def server_modes(tmp: Path) -> bool:
    path = ROOT / "tests" / "llm" / "fake_server.py"
    if not path.exists():
        print("fake-server modes: skipped (tests/llm/fake_server.py is missing)")
        return True
    fake = _module(path)
    fake.gzip_bomb(700)  # made before the first request that sends it (else that request times out instead)
    failures = []
    env = {**os.environ, "OPENAI_API_KEY": SECRET, "CAUSALPLAN_CACHE_DIR": str(tmp / "cache")}
    for mode in fake.MODES:
        with fake.fake_server(mode, hang_s=4.0, retry_after="1") as srv:
            cmd = [sys.executable, "-m", "causalplan", "run", "--object", "wall_lamp", "--task", "troubleshooting",
                   "--fault", "Lightbulb", "--planner", "llm", "--llm", "openai:fake", "--base-url", srv.url, "--json",
                   "-o", "timeout_s=1", "-o", "step_timeout_s=8", "-o", "retries=2"]
            proc = subprocess.run(cmd, capture_output=True, text=True, env=env, timeout=300, cwd=tmp)
        records = [line for line in proc.stdout.splitlines() if line.startswith("{")]
        last = proc.stderr.strip().splitlines()[-1] if proc.stderr.strip() else ""
        problem = ""
        if "Traceback" in proc.stderr:
            problem = "traceback"
        elif SECRET in proc.stdout + proc.stderr:
            problem = "the API key was printed"
        elif mode in ANSWERING and (proc.returncode != 0 or not records):
            problem = f"no record (exit {proc.returncode}: {last[:160]})"
        elif mode not in ANSWERING | EITHER and (proc.returncode != 2 or records or not last.startswith("error: ")):
            problem = f"exit {proc.returncode}, {len(records)} records, last line {last[:160]!r}"
        elif mode in EITHER and not ((proc.returncode == 0 and records) or (proc.returncode == 2 and last.startswith("error: "))):
            problem = f"exit {proc.returncode}: {last[:160]}"
        outcome = "record" if records else (last[:100] or f"exit {proc.returncode}")
        print(f"  {mode:<14} {outcome}")
        if problem:
            failures.append(f"{mode}: {problem}")
    return _report("fake-server modes", len(fake.MODES), failures, "handled (a record, or one clean error and no record)")


def concurrent_runs(tmp: Path) -> bool:
    config = tmp / "shared.yaml"
    config.write_text(yaml.safe_dump({
        "name": "shared", "objects": ["wall_lamp", "flashlight", "desk_lamp"], "tasks": ["assembly", "troubleshooting"],
        "planners": [{"name": "greedy"}, {"name": "random"}, {"name": "oracle"}], "runs": 20, "seed": 5,
    }), encoding="utf-8")
    store = tmp / "shared.sqlite"
    cmd = [sys.executable, "-m", "causalplan", "experiment", "run", str(config), "--store", str(store),
           "--workers", "1", "--no-progress"]
    procs = [subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, cwd=tmp) for _ in range(2)]
    outs = [p.communicate(timeout=900) for p in procs]
    failures = []
    played = []
    for i, (p, (out, err)) in enumerate(zip(procs, outs, strict=True)):
        if p.returncode != 0 or "Traceback" in err:
            failures.append(f"run {i}: exit {p.returncode}: {err.strip().splitlines()[-1:] or ''}")
        m = re.search(r"(\d+) episodes played", out)
        played.append(int(m.group(1)) if m else -1)
    with sqlite3.connect(store) as conn:
        stored, distinct = conn.execute(
            "SELECT count(*), count(DISTINCT episode_key) FROM episodes WHERE experiment_id = 'shared'").fetchone()
    total = len(expand(load_config(config)))
    print(f"  grid {total} episodes; played {played} (sum {sum(played)}); stored {stored} ({distinct} distinct)")
    if stored != total or distinct != total:
        failures.append(f"stored {stored} episodes ({distinct} distinct) of {total}")
    if sum(played) != total:
        failures.append(f"the runs played {sum(played)} episodes for a grid of {total} (work repeated or lost)")
    return _report("two concurrent runs", 1, ["; ".join(failures)] if failures else [], "finished the grid once")


def _children(pid: int) -> list[int]:
    """Pids whose parent is ``pid`` (Linux /proc; empty elsewhere)."""
    out = []
    for stat in Path("/proc").glob("[0-9]*/stat"):
        try:
            fields = stat.read_text().rsplit(")", 1)[1].split()
        except OSError:
            continue
        if int(fields[1]) == pid:
            out.append(int(stat.parent.name))
    return out


def _alive(pid: int) -> bool:
    try:
        state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except OSError:
        return False
    return state != "Z"


def kill_resume(tmp: Path) -> bool:
    config = tmp / "killed.yaml"
    config.write_text(yaml.safe_dump({
        "name": "killed", "objects": ["wall_lamp", "flashlight", "desk_lamp", "kerosene_lamp"],
        "tasks": ["assembly", "troubleshooting"], "planners": [{"name": "greedy"}, {"name": "random"}],
        "runs": 30, "seed": 9,
    }), encoding="utf-8")
    store = tmp / "killed.sqlite"
    cmd = [sys.executable, "-m", "causalplan", "experiment", "run", str(config), "--store", str(store),
           "--workers", "2", "--no-progress"]
    failures = []
    kills = 0
    for delay in (4.0, 6.0):
        proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, cwd=tmp)
        time.sleep(delay)
        workers = _children(proc.pid)
        if proc.poll() is None:
            proc.kill()
            kills += 1
        proc.wait()
        deadline = time.monotonic() + 10
        while any(_alive(w) for w in workers) and time.monotonic() < deadline:
            time.sleep(0.2)
        if left := [w for w in workers if _alive(w)]:
            failures.append(f"{len(left)} worker(s) outlived the killed run")
    resumed = subprocess.run(cmd, capture_output=True, text=True, cwd=tmp, timeout=900)
    if resumed.returncode != 0 or "Traceback" in resumed.stderr:
        failures.append(f"resume: exit {resumed.returncode}")
    with sqlite3.connect(store) as conn:
        stored, distinct = conn.execute(
            "SELECT count(*), count(DISTINCT episode_key) FROM episodes WHERE experiment_id = 'killed'").fetchone()
        integrity = conn.execute("PRAGMA integrity_check").fetchone()[0]
    total = len(expand(load_config(config)))
    print(f"  {kills} kill -9, then resume: stored {stored} ({distinct} distinct) of {total}; integrity {integrity}")
    if not stored == distinct == total or integrity != "ok":
        failures.append(f"stored {stored} ({distinct} distinct) of {total}, integrity {integrity}")
    return _report("kill -9 and resume", 1, ["; ".join(failures)] if failures else [], "complete, no duplicates, no orphans")


def third_round(tmp: Path) -> bool:
    """The third round of probes: what got through the first two (names are in the bad object files)."""
    import json

    from causalplan.limits import MAX_INT

    failures: list[str] = []
    total = 0
    run = ["run", "--object", "wall_lamp", "--task", "troubleshooting"]
    config = tmp / "grid.yaml"
    config.write_text(yaml.safe_dump({"name": "g", "objects": ["wall_lamp"], "tasks": ["troubleshooting"], "runs": 1,
                                      "planners": [{"name": "greedy"}]}), encoding="utf-8")
    lines: list[tuple[str, list[str], str]] = [
        ("run --seed 10^30", [*run, "--seed", "9" * 30], "--seed"),
        ("run --seed 2^63-1 --runs 2", [*run, "--seed", str(MAX_INT), "--runs", "2"], "the last run's seed passes"),
        ("run --runs 10^9", [*run, "--runs", "1000000000"], "--runs"),
        ("run --runs 400000 (3 faults)", [*run, "--runs", "400000"], "at most 1,000,000"),
        ("experiment run --store sqlite://", ["experiment", "run", str(config), "--store", "sqlite://"], "in-memory"),
        ("experiment run --store sqlite:///:memory:", ["experiment", "run", str(config), "--store", "sqlite:///:memory:"],
         "in-memory"),
    ]
    for what, args, fragment in lines:
        total += 1
        if problem := _one_line_error(args, fragment, tmp):
            failures.append(f"{what}: {problem}")
        print(f"  {what}: {'one line' if not problem else problem}")

    path = ROOT / "tests" / "llm" / "fake_server.py"
    fake = _module(path)
    fake.gzip_bomb(700)
    env = {**os.environ, "PYTHONPATH": str(ROOT / "src"), "CAUSALPLAN_CACHE_DIR": str(tmp / "cache")}
    for mode in ("gzip-bomb", "gzip-bomb-500", "huge-body"):
        total += 1
        with fake.fake_server(mode, bomb_mib=700) as srv:
            started = time.perf_counter()
            proc = subprocess.run([sys.executable, "-c", fake.MEMORY_CLIENT, srv.url], capture_output=True, text=True, env=env,
                                  timeout=600)
            seconds = time.perf_counter() - started
        try:
            result = json.loads(proc.stdout.strip().splitlines()[-1])
        except (IndexError, ValueError):
            result = {"outcome": f"exit {proc.returncode}: {proc.stderr[-200:]}", "max_rss_mb": float("nan")}
        print(f"  {mode} (700 MiB decoded): peak RSS {result['max_rss_mb']:.0f} MB, {seconds:.1f} s: {result['outcome'][:150]}")
        if not result["max_rss_mb"] < 300 or "malformed response" not in result["outcome"]:
            failures.append(f"{mode}: {result}")

    for mode in ("ok", "logprob-strings"):
        with fake.fake_server(mode) as srv:
            cmd = [sys.executable, "-m", "causalplan", "run", "--object", "wall_lamp", "--task", "troubleshooting",
                   "--fault", "Lightbulb", "--planner", "llm+hcm", "--llm", "openai:fake", "--base-url", srv.url,
                   "--beta", "logprobs", "--json", "-o", "retries=2", "--no-cache"]
            strict = subprocess.run(cmd, capture_output=True, text=True, env=env, timeout=300, cwd=tmp)
            allowed = subprocess.run([*cmd, "-o", "logprobs_fallback=true"], capture_output=True, text=True, env=env,
                                     timeout=300, cwd=tmp)
        total += 1
        last = strict.stderr.strip().splitlines()[-1:] or [""]
        records = [line for line in allowed.stdout.splitlines() if line.startswith("{")]
        sources = set(re.findall(r'"beta_source":\s*"(\w+)"', allowed.stdout))
        ok = strict.returncode == 2 and "logprobs_fallback" in last[0] and records and sources == {"fallback"}
        print(f"  beta logprobs, server mode {mode}: strict exit {strict.returncode} ({last[0][:90]}…); "
              f"with logprobs_fallback: {len(records)} record(s), beta_source {sorted(sources)}")
        if not ok:
            failures.append(f"beta logprobs / {mode}: strict exit {strict.returncode}, fallback sources {sources}")

    total += 1
    try:
        import tempfile as tf

        from starlette.testclient import TestClient

        from causalplan.assist import AssistStore
        from causalplan.assist.web import create_app

        bad = (FIXTURES / "bad_objects" / "surrogate_part.yaml").read_bytes()
        before = {p for p in Path(tf.gettempdir()).glob("causalplan-assist-*/**/*") if p.is_file()}
        client = TestClient(create_app(str(tmp / "assist.sqlite")), base_url="http://127.0.0.1")
        page = client.post("/sessions", data={"task": "troubleshooting", "planner": "greedy"},
                           files={"object_file": ("lamp.yaml", bad, "application/x-yaml")})
        left = {p for p in Path(tf.gettempdir()).glob("causalplan-assist-*/**/*") if p.is_file()} - before
        sessions = AssistStore(tmp / "assist.sqlite").sessions()
        print(f"  upload with a surrogate part name: HTTP {page.status_code}, {len(sessions)} session(s), "
              f"{len(left)} file(s) left")
        if page.status_code != 400 or sessions or left:
            failures.append(f"upload: HTTP {page.status_code}, {len(sessions)} sessions, {len(left)} files left")
    except ImportError:
        print("  upload: skipped (starlette is missing)")

    total += 1
    label = ' =HYPERLINK("http://y")'
    config.write_text(yaml.safe_dump({"name": "csv", "objects": ["wall_lamp"], "tasks": ["troubleshooting"], "runs": 1,
                                      "planners": [{"name": "greedy", "label": label}]}), encoding="utf-8")
    from causalplan.experiments import run_experiment
    from causalplan.report import build_report

    run_experiment(load_config(config), tmp / "csv.sqlite", workers=1, progress=False)
    build_report(tmp / "csv.sqlite", tmp / "report")
    raw = [c for name in ("cells.csv", "averages.csv")
           for c in (tmp / "report" / name).read_text(encoding="utf-8").replace('""', '"').split(",") if "HYPERLINK" in c]
    neutral = all(c.lstrip('"').startswith("'") for c in raw)
    print(f"  label {label!r} in cells.csv / averages.csv: {len(raw)} cell(s), {'all' if neutral else 'NOT all'} prefixed with '")
    if not raw or not neutral:
        failures.append(f"csv: {raw}")
    return _report("third-round probes", total, failures, "held")


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--skip-server", action="store_true", help="Skip the fake-server modes.")
    parser.add_argument("--skip-concurrent", action="store_true", help="Skip the concurrent runs and kill -9 / resume.")
    args = parser.parse_args()
    ok = True
    with tempfile.TemporaryDirectory(prefix="causalplan-robustness-") as folder:
        tmp = Path(folder)
        os.environ["CAUSALPLAN_CACHE_DIR"] = str(tmp / "cache")
        probes: list[Callable[[Path], bool]] = [bad_objects, bad_configs, bad_command_lines, oversized]
        if not args.skip_server:
            probes += [server_modes, third_round]
        if not args.skip_concurrent:
            probes += [concurrent_runs, kill_resume]
        for probe in probes:
            sub = tmp / probe.__name__
            sub.mkdir()
            ok &= probe(sub)
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
