"""The report of a store of every kind of row, read in one streamed pass, equals the report that held every row
(the golden files of ``golden_report.py``, written by the report before it streamed); and it holds no more rows
than its decision log shows. On SQLite and PostgreSQL (the ``store_url`` fixture)."""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest
from golden_report import GOLDEN, report_tables
from report_helpers import make_store

from causalplan.experiments import Store
from causalplan.report import build_report


def test_the_streamed_report_has_the_tables_of_the_report_that_held_every_row(tmp_path: Path, store_url: str) -> None:
    found = report_tables(tmp_path, store_url)
    golden = {p.name: p.read_text(encoding="utf-8") for p in sorted(GOLDEN.iterdir())}
    assert sorted(found) == sorted(golden)
    for name, text in golden.items():
        assert found[name].splitlines() == text.splitlines(), name


def test_the_report_holds_one_streamed_row_at_a_time_and_reads_whole_rows_only_for_its_log(
    tmp_path: Path, store_url: str, monkeypatch: pytest.MonkeyPatch
) -> None:
    """120 episodes, a decision log of at most 5: the report reads 5 rows with their steps (Store.episodes), and of
    the rows it streams no more than one is alive at a time (the rows are not kept: only their sums)."""
    store = make_store(tmp_path, store_url, name="many", objects=["wall_lamp"], tasks=["assembly"], runs=40,
                       planners=[{"name": "greedy"}, {"name": "random"}, {"name": "oracle"}], comparisons=None)
    counts = {"made": 0, "freed": 0, "alive": 0, "whole": 0}

    class Row(dict):  # type: ignore[type-arg]
        def __del__(self) -> None:
            counts["freed"] += 1

    stream, episodes = Store.stream_episodes, Store.episodes

    def counted_stream(self: Store, *args: Any, **kwargs: Any) -> Iterator[dict[str, Any]]:
        for row in stream(self, *args, **kwargs):
            counts["alive"] = max(counts["alive"], counts["made"] - counts["freed"])
            counts["made"] += 1
            yield Row(row)

    def counted_episodes(self: Store, *args: Any, **kwargs: Any) -> list[dict[str, Any]]:
        rows = episodes(self, *args, **kwargs)
        counts["whole"] += len(rows)
        return rows

    monkeypatch.setattr(Store, "stream_episodes", counted_stream)
    monkeypatch.setattr(Store, "episodes", counted_episodes)
    result = build_report(store, tmp_path / "out", max_log_episodes=5)
    assert counts["made"] == 120  # one pass (no axis, no elicitation: no other)
    assert counts["alive"] <= 1
    assert counts["whole"] == 3  # run 0 of each of the 3 cells, with its steps
    assert "3 of 120 episodes (run 0 of each cell)" in result.html.read_text(encoding="utf-8")
    assert [r["episodes"] for r in result.cells] == [40, 40, 40]

    swept = make_store(tmp_path / "swept", store_url, name="swept", objects=["wall_lamp"], tasks=["assembly"], runs=4,
                       alpha=[0.7, 0.9], causal_model=["expert", "none"], comparisons=None,
                       planners=[{"name": "greedy"}, {"name": "greedy", "label": "evolving", "options": {"evolve": True}}])
    counts.update(made=0, freed=0, alive=0, whole=0)
    result = build_report(swept, tmp_path / "swept-out", experiment="swept", max_log_episodes=5)
    assert counts["made"] == 2 * 32 and counts["alive"] <= 1  # the axes (causal model, α, evolving) in one more pass
    assert {p.name for p in (tmp_path / "swept-out").glob("fig_*.svg")} >= {"fig_alpha_assembly.svg",
                                                                          "fig_evolve_assembly.svg"}
