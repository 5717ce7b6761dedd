"""Helpers for the experiment tests: small configs and store snapshots."""

from __future__ import annotations

import subprocess
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import yaml

from causalplan.experiments import Store, comparable

REFERENCE_PLANNERS: list[dict[str, Any]] = [
    {"name": "greedy", "label": "greedy+hcm"},
    {"name": "greedy", "label": "greedy", "options": {"prior": "none"}},
    {"name": "random"},
    {"name": "oracle"},
]


def write_config(path: Path, **fields: Any) -> Path:
    raw: dict[str, Any] = {
        "name": "t",
        "objects": ["wall_lamp", "flashlight"],
        "tasks": ["assembly", "troubleshooting"],
        "planners": REFERENCE_PLANNERS,
        "runs": 2,
        "seed": 11,
    }
    raw.update(fields)
    path.write_text(yaml.safe_dump(raw, sort_keys=False), encoding="utf-8")
    return path


def snapshot(store: str | Path, experiment: str | None = None) -> list[dict[str, Any]]:
    """Every stored episode without what differs between runs (timing, provenance, LLM latency)."""
    st = Store(store, migrate=False)
    try:
        rows = st.episodes(experiment)
    finally:
        st.close()
    return [comparable(r) for r in rows]


def first_difference(a: list[dict[str, Any]], b: list[dict[str, Any]]) -> str:
    """A short description of where two snapshots differ (for assertion messages)."""
    keys_a, keys_b = [r["episode_key"] for r in a], [r["episode_key"] for r in b]
    if keys_a != keys_b:
        return f"episode keys differ: only in first {sorted(set(keys_a) - set(keys_b))[:5]}, " \
               f"only in second {sorted(set(keys_b) - set(keys_a))[:5]}"
    for ra, rb in zip(a, b, strict=True):
        if ra != rb:
            fields = {k: (ra.get(k), rb.get(k)) for k in ra if ra.get(k) != rb.get(k)}
            return f"{ra['episode_key']}: {str(fields)[:1500]}"
    return "no difference"


_ENGINES: dict[str, Any] = {}


def query_store(store: str | Path, sql: str = "SELECT count(*) FROM episodes") -> int:
    """One number from a store while runs write it (0 until its tables exist): a SQLite file is opened
    read-only (this never creates or migrates it), a URL through SQLAlchemy."""
    import sqlite3

    import sqlalchemy as sa

    text = str(store)
    if "://" not in text:
        if not Path(text).exists():
            return 0
        try:
            con = sqlite3.connect(f"file:{text}?mode=ro", uri=True, timeout=10)
            try:
                return int(con.execute(sql).fetchone()[0])
            finally:
                con.close()
        except sqlite3.OperationalError:  # tables not created yet
            return 0
    engine = _ENGINES.get(text)
    if engine is None:
        engine = _ENGINES[text] = sa.create_engine(text, poolclass=sa.pool.NullPool)  # no idle connection kept
    try:
        with engine.connect() as conn:
            return int(conn.execute(sa.text(sql)).scalar_one())
    except sa.exc.ProgrammingError:  # tables not created yet
        return 0


def stored_count(store: str | Path) -> int:
    return query_store(store, "SELECT count(*) FROM episodes")


def lease_count(store: str | Path) -> int:
    return query_store(store, "SELECT count(*) FROM episode_leases")


def run_and_kill(cmd: Sequence[str], victim: Callable[[subprocess.Popen[str]], Any], env: dict[str, str] | None = None,
                 ) -> tuple[subprocess.CompletedProcess[str], int]:
    """Run ``cmd``; every 50 ms ask ``victim(proc)`` for a process to kill (a ``psutil.Process``, or None
    not yet) and SIGKILL the first one it names, within 110 s. Returns the run's outcome and the pid killed (0: none)."""
    proc = subprocess.Popen(list(cmd), stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env)
    killed = 0
    try:
        deadline = time.monotonic() + 110
        while not killed and proc.poll() is None and time.monotonic() < deadline:
            target = victim(proc)
            if target is not None:
                target.kill()
                killed = target.pid
            else:
                time.sleep(0.05)
        out, err = proc.communicate(timeout=120)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.communicate(timeout=30)
    return subprocess.CompletedProcess(proc.args, proc.returncode, out, err), killed
