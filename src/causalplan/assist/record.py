"""A session as an episode record of kind ``assist`` (what the report and ``--list`` read), and the
names of a session's states and stored answers."""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

from causalplan.assist.loading import session_object
from causalplan.assist.store import AssistError, AssistStore, SessionRow, StoredStep
from causalplan.errors import CausalplanError
from causalplan.objects import ObjectModel, Task
from causalplan.planners.record import CausalModelRef, DecisionLog, EpisodeRecord, ExtraLog

AUTO = "auto"
ONGOING, SOLVED, UNSOLVED = "ongoing", "solved", "unsolved"
#: ``ExtraLog.values["assist"]`` of a step the assistant chose, not the planner: a skipped step offered again.
OFFERED_AGAIN = "offered again"


def offered_again(info: DecisionLog) -> bool:
    """Whether a step's log marks a skipped step the assistant offered again."""
    return isinstance(info, ExtraLog) and info.values.get("assist") == OFFERED_AGAIN


def session_record(row: SessionRow, steps: Sequence[StoredStep], obj: ObjectModel | None = None, *,
                   status: str | None = None) -> EpisodeRecord:
    """A session as an episode record of kind ``assist`` (for the report and ``--list``)."""
    obj = obj or session_object(row)
    task = Task(row.task)
    status = status or row.status
    attrs = obj.attributes(task)
    n_actions = len(attrs)
    bonus = obj.n_pairs + obj.n_parts
    found = [s.step.attribute for s in steps if s.step.observation]
    solved = status == SOLVED
    k = 1 if task is Task.TROUBLESHOOTING else (len(found) if solved else max(1, len(obj.connections)))
    return EpisodeRecord(
        object=obj.name, task=str(task), fault=found[-1] if solved and task is Task.TROUBLESHOOTING else None,
        causal_model=CausalModelRef(name=str(row.causal_model.get("name", "")), source=str(row.causal_model.get("source", ""))),
        planner=row.planner, planner_settings=row.planner_settings, seed=row.seed, kind="assist",
        steps=[s.step for s in steps], initial_belief=row.initial_belief, terminal=solved,
        max_reward=bonus - (k - 1), basu_max_reward=n_actions - k,
        experiment_id="assist", episode_key=f"session {row.id} ({status})", planner_label=row.planner, run_index=row.id,
        provenance={"status": status, "object_source": row.object_source, "session": row.id,
                    "answers": "".join(s.answer[0] if s.answer != AUTO else "-" for s in steps)},
        created_at=row.created_at,
    )  # type: ignore[call-arg]  # the totals are filled in from the steps


def session_rows(store: AssistStore) -> list[dict[str, Any]]:
    """Every session as a store row of the pseudo-experiment ``assist`` (what the report reads)."""
    rows = []
    for row in store.sessions():
        try:
            record = session_record(row, store.steps(row.id))
        except CausalplanError as exc:  # e.g. a stored object file that no longer loads with this version
            raise AssistError(f"session {row.id}: cannot be read ({exc})") from None
        rows.append({**record.to_row(), "id": row.id})
    return rows
