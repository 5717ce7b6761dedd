"""PostgreSQL as a results store: the same results, report and `failures` table as SQLite, a SIGTERM
handled as on SQLite, and a store URL's password never printed, logged, stored or written into a report."""

from __future__ import annotations

import json
import logging
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
import sqlalchemy as sa
import yaml
from experiment_helpers import first_difference, lease_count, query_store, snapshot, stored_count
from typer.testing import CliRunner

from causalplan.cli import app
from causalplan.experiments import Store, load_config
from causalplan.experiments.grid import expand
from causalplan.objects import CATALOGUE
from pg_helpers import PgServer

FIXTURES = Path(__file__).resolve().parents[1] / "fixtures"
#: Bounds on waits (seconds): they tell a hang from a slow machine, never a speed.
WAIT_S = 120


def _llm_config(tmp_path: Path) -> Path:
    """A small grid with scripted LLM planners (their answers have failure classes) and greedy."""
    answers = tmp_path / "answers.json"
    fixture = json.loads((FIXTURES / "failure_answers.json").read_text(encoding="utf-8"))
    answers.write_text(json.dumps([a["text"] for a in fixture["llm"]]), encoding="utf-8")
    config = {
        "name": "pgrep", "objects": ["wall_lamp", "flashlight"], "tasks": ["troubleshooting", "assembly"], "runs": 1,
        "seed": 4, "faults": 2, "comparisons": [["llm+hcm", "llm"]],
        "planners": [{"name": "llm", "options": {"llm": f"scripted:{answers}"}},
                     {"name": "llm+hcm", "options": {"llm": f"scripted:{answers}"}}, {"name": "greedy"}],
    }
    path = tmp_path / "pgrep.yaml"
    path.write_text(yaml.safe_dump(config), encoding="utf-8")
    return path


def _cli(*args: str) -> tuple[int, str, str]:
    result = CliRunner().invoke(app, list(args))
    return result.exit_code, result.stdout, result.stderr


def test_report_and_failures_are_the_same_on_postgresql_and_sqlite(tmp_path: Path, pg_url: str) -> None:
    config = _llm_config(tmp_path)
    lite = str(tmp_path / "s.sqlite")
    for store in (lite, pg_url):
        code, _, err = _cli("experiment", "run", str(config), "--store", store, "--workers", "1", "--no-progress")
        assert code == 0, err
    a, b = snapshot(lite), snapshot(pg_url)
    assert len(a) == len(expand(load_config(config))) and a == b, first_difference(a, b)
    outs = {}
    for name, store in (("sqlite", lite), ("postgresql", pg_url)):
        code, _, err = _cli("report", store, "--out", str(tmp_path / name))
        assert code == 0, err
        outs[name] = {p.name: p.read_bytes() for p in sorted((tmp_path / name).iterdir()) if p.suffix in (".csv", ".md")}
        for by in ("model", "object", "task"):
            code, text, err = _cli("failures", store, "--by", by)
            assert code == 0, err
            outs[name][f"failures --by {by}"] = text.encode()
    assert "cells.csv" in outs["sqlite"] and "failures.csv" in outs["sqlite"]
    differ = [k for k in outs["sqlite"] if k != "report.md" and outs["sqlite"][k] != outs["postgresql"].get(k)]
    assert not differ, f"the tables differ between the databases: {differ}"
    # report.md differs only in its provenance: the store's name (and the time it was created)
    lines = [[line for line in outs[n]["report.md"].decode().splitlines() if "store" not in line and "created" not in line]
             for n in ("sqlite", "postgresql")]
    assert lines[0] == lines[1]


def test_a_store_password_is_never_printed_logged_stored_or_reported(
    tmp_path: Path, pg_server: PgServer, pg_url: str, caplog: pytest.LogCaptureFixture
) -> None:
    secret = pg_server.password
    assert secret in pg_url
    config = _llm_config(tmp_path)
    caplog.set_level(logging.DEBUG)
    code, out, err = _cli("experiment", "run", str(config), "--store", pg_url, "--workers", "1", "--no-progress")
    assert code == 0, err
    results = [line for line in out.splitlines() if line.startswith(("results:", "next:"))]
    assert len(results) == 2 and all("postgresql+psycopg://postgres:***@/" in line for line in results), out
    texts = {"experiment run": out + err}
    # the password kept out of the URL (libpq reads PGPASSWORD): the `next:` line is one to paste
    bare = pg_url.replace(f":{secret}@", "@")
    with pytest.MonkeyPatch.context() as env:
        env.setenv("PGPASSWORD", secret)
        code, out, err = _cli("experiment", "run", str(config), "--store", bare, "--no-progress")
    assert code == 0, err
    assert f"next: causalplan report {bare}" in out.splitlines(), out
    texts["experiment run (PGPASSWORD)"] = out + err
    code, out, err = _cli("report", pg_url, "--out", str(tmp_path / "report"))
    assert code == 0, err
    texts["report"] = out + err
    html = (tmp_path / "report" / "report.html").read_text(encoding="utf-8")
    assert "postgresql+psycopg://postgres:***@/" in html  # the provenance names the store, masked as every line does
    texts.update({f"report/{p.name}": p.read_text(encoding="utf-8", errors="replace")
                  for p in (tmp_path / "report").iterdir() if p.is_file()})
    code, out, err = _cli("failures", pg_url)
    assert code == 0, err
    texts["failures"] = out + err
    for args in (("failures", pg_url, "--experiment", "nope"), ("report", pg_url, "--experiment", "nope")):
        code, out, err = _cli(*args)  # an error that names the store
        assert code == 2 and "***" in err, err
        texts[" ".join(args[:1]) + " (error)"] = out + err
    with Store(pg_url, migrate=False) as st:  # everything stored, as text
        assert "***" in st.url and secret not in st.url
        with st.engine.connect() as conn:
            for table in sa.inspect(conn).get_table_names():
                rows = conn.execute(sa.text(f'SELECT * FROM "{table}"')).all()
                texts[f"table {table}"] = "\n".join(map(str, rows))
    texts["log"] = "\n".join(r.getMessage() for r in caplog.records)
    leaked = [where for where, text in texts.items() if secret in text]
    assert not leaked, f"the password shows in: {leaked}"


def test_sigterm_mid_run_on_postgresql_releases_everything_and_a_rerun_completes(tmp_path: Path, pg_url: str) -> None:
    from experiment_helpers import write_config

    # 4 runs: a run stores its fast episodes in batches, and a grid of 1 run was over before the signal came
    config = write_config(tmp_path / "sig.yaml", name="sig", objects=list(CATALOGUE), runs=4, seed=6)
    total = len(expand(load_config(config)))
    cmd = [sys.executable, "-m", "causalplan", "experiment", "run", str(config), "--store", pg_url, "--workers", "2",
           "--no-progress"]
    # the child gets SIGINT and SIGTERM at their defaults, however this suite was started
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, start_new_session=True,
                            preexec_fn=lambda: [signal.signal(s, signal.SIG_DFL) for s in (signal.SIGINT, signal.SIGTERM)])
    try:
        deadline = time.monotonic() + WAIT_S
        while stored_count(pg_url) < 40:
            assert proc.poll() is None, proc.communicate()[1]
            assert time.monotonic() < deadline, f"nothing stored within {WAIT_S} s"
            time.sleep(0.05)
        os.kill(proc.pid, signal.SIGTERM)
        _, err = proc.communicate(timeout=WAIT_S)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait(timeout=30)
    assert proc.returncode == 128 + signal.SIGTERM, err
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("terminated: "), err
    stored = stored_count(pg_url)
    assert 0 < stored < total and lease_count(pg_url) == 0
    rerun = subprocess.run(cmd, capture_output=True, text=True, timeout=WAIT_S)
    assert rerun.returncode == 0, rerun.stderr
    assert f"{total - stored} episodes played, {stored} already stored, {total} in the grid" in rerun.stdout
    assert query_store(pg_url, "SELECT count(DISTINCT episode_key) FROM episodes") == stored_count(pg_url) == total
