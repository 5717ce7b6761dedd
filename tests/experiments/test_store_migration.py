"""Stores written before the typed episode record (tests/fixtures/store_v0.sqlite, written by 57e6b83 from
tests/fixtures/store_v0.yaml) open, migrate (m003_typed_records) and report with the current code."""

from __future__ import annotations

import json
import shutil
import sqlite3
from pathlib import Path

import pytest

from causalplan.experiments import Store
from causalplan.planners.decision_log import format_episode
from causalplan.planners.record import EpisodeRecord, GreedyLog, HybridLog, LLMLog, POMCPLog
from causalplan.report.build import build_report

FIXTURE = Path(__file__).resolve().parents[1] / "fixtures" / "store_v0.sqlite"


@pytest.fixture
def old_store(tmp_path: Path) -> Path:
    path = tmp_path / "store_v0.sqlite"
    shutil.copyfile(FIXTURE, path)
    return path


def _raw_rows(path: Path) -> dict[str, dict[str, object]]:
    with sqlite3.connect(path) as conn:
        conn.row_factory = sqlite3.Row
        return {r["episode_key"]: dict(r) for r in conn.execute("SELECT * FROM episodes")}


def test_the_fixture_is_an_old_store(old_store: Path) -> None:
    with sqlite3.connect(old_store) as conn:
        assert [r[0] for r in conn.execute("SELECT name FROM migrations")] == ["m001_initial", "m002_episode_cell_index"]
    rows = _raw_rows(old_store)
    assert {r["planner_label"] for r in rows.values()} == {"greedy+hcm", "pomcp", "llm", "llm+hcm"}
    hybrid = json.loads(next(r for r in rows.values() if r["planner_label"] == "llm+hcm")["trajectory"])  # type: ignore[arg-type]
    assert "belief_before" in hybrid[0]["info"] and "type" not in hybrid[0]["info"]


def test_every_old_episode_reads_as_a_typed_record(old_store: Path) -> None:
    before = _raw_rows(old_store)
    with Store(old_store) as st:
        assert "m003_typed_records" in st.applied_migrations()
        records = st.records()
    assert len(records) == len(before) == 12
    kinds = {"greedy+hcm": GreedyLog, "pomcp": POMCPLog, "llm": LLMLog, "llm+hcm": HybridLog}
    for record in records:
        old = before[record.episode_key]  # type: ignore[index]
        old_steps = json.loads(old["trajectory"])  # type: ignore[arg-type]
        # the totals agree with the steps, and nothing was lost from what the old row held
        assert (record.n_steps, record.reward, record.basu_reward) == (old["steps"], old["reward"], old["basu_reward"])
        assert record.reward_pct == pytest.approx(old["reward_pct"])
        assert record.prompt_tokens == old["prompt_tokens"] and record.causal_model is not None
        assert record.causal_model.name == "expert"
        assert [s.action for s in record.steps] == [s["action"] for s in old_steps]
        assert all(isinstance(s.info, kinds[record.planner_label]) for s in record.steps)  # type: ignore[index]
        if record.planner_label == "llm+hcm":
            # the belief replayed from the stored change equals the two copies the old row kept
            beliefs = record.beliefs()
            assert beliefs is not None
            assert [b.before for b in beliefs] == [s["info"]["belief_before"] for s in old_steps]
            assert [b.after for b in beliefs] == [s["info"]["belief_after"] for s in old_steps]
            assert [s.info.llm.raw for s in record.steps] == [s["info"]["llm"]["raw"] for s in old_steps]  # type: ignore[union-attr]
            assert "Final action taken" in format_episode(record)
        else:
            assert record.initial_belief is None  # old greedy rows never stored their prior
    assert EpisodeRecord.from_row(json.loads(records[0].to_json())) == records[0]


def test_the_report_builds_from_an_old_store(old_store: Path, tmp_path: Path) -> None:
    result = build_report(old_store, tmp_path / "report")
    html = result.html.read_text(encoding="utf-8")
    assert html.count('<details class="episode"') == 12
    assert "belief before → after" in html and "conflict" not in html  # the hybrid's belief row, as before
    assert {r["planner"] for r in result.cells} == {"greedy+hcm", "pomcp", "llm", "llm+hcm"}


def test_migrated_rows_are_smaller(old_store: Path) -> None:
    before = {k: len(r["trajectory"]) for k, r in _raw_rows(old_store).items()}  # type: ignore[arg-type]
    Store(old_store).close()
    after = {k: len(r["trajectory"]) for k, r in _raw_rows(old_store).items()}  # type: ignore[arg-type]
    hybrid = [k for k in before if k.endswith("/llm+hcm")]
    assert hybrid and all(after[k] < before[k] for k in hybrid)
