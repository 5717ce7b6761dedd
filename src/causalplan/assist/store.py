"""The assistant's sessions in the results store (tables ``assist_sessions`` / ``assist_steps``,
migration ``m005_assist_sessions`` of :mod:`causalplan.experiments.store`).

A session row holds what was played (the object — its file's text unless it is from the
catalogue —, the task, the planner and its options, the causal model, the seed), the totals
for listings, the suggestion shown and not yet answered (``pending``) and a ``revision`` that
every write increments: a write names the revision it was computed from and fails with
:class:`SessionChanged` if another process (the terminal, another browser tab) wrote first.
Each answered step is one ``assist_steps`` row, written in its own transaction as it happens,
so quitting or a crash loses nothing that was answered.
"""

from __future__ import annotations

import json
import os
from dataclasses import dataclass
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

import sqlalchemy as sa

from causalplan.errors import CausalplanError
from causalplan.experiments.store import ASSIST_SESSIONS, ASSIST_STEPS, Store
from causalplan.limits import MAX_INT
from causalplan.planners.record import Step
from causalplan.redact import redact


class AssistError(CausalplanError):
    """A session that cannot be found, continued or answered as asked."""


class SessionChanged(AssistError):
    """The session was changed elsewhere (another terminal or browser tab) since it was read."""


def default_store_path() -> Path:
    """Where sessions are kept unless ``--store`` says: ``$XDG_DATA_HOME/causalplan/assist.sqlite``
    (``~/.local/share/causalplan/assist.sqlite`` without it)."""
    base = os.environ.get("XDG_DATA_HOME") or str(Path.home() / ".local" / "share")
    return Path(base) / "causalplan" / "assist.sqlite"


def _now() -> str:
    return datetime.now(UTC).isoformat(timespec="milliseconds")


@dataclass(frozen=True)
class SessionRow:
    id: int
    object: str
    object_source: str
    object_yaml: str | None
    task: str
    planner: str
    planner_options: dict[str, Any]
    planner_settings: dict[str, Any]
    causal_model: dict[str, Any]
    initial_belief: dict[str, float] | None
    seed: int
    status: str
    steps: int
    reward: int
    pending: dict[str, Any] | None
    revision: int
    created_at: str
    updated_at: str

    @classmethod
    def from_db(cls, row: Any) -> SessionRow:
        data = dict(row)
        for name in ("planner_options", "planner_settings", "causal_model", "initial_belief", "pending"):
            data[name] = json.loads(data[name]) if data[name] is not None else None
        return cls(**data)


@dataclass(frozen=True)
class StoredStep:
    """One answered step: the person's answer (``y``, ``n``, ``s``, ``d``; ``auto`` for a wasted
    step the planner made without asking: a repeat or an invalid action) and the step's record."""

    position: int
    answer: str
    step: Step


class AssistStore:
    """Sessions in one results store (a :class:`~causalplan.experiments.store.Store`, a path or a URL)."""

    def __init__(self, store: Store | str | Path):
        self.store = store if isinstance(store, Store) else Store(store)
        self.url = self.store.url

    @property
    def option(self) -> str:
        """`` --store PATH`` to name this store on the command line (its file, or its URL with the password
        masked), or ``""`` for the default store: what a hint's command needs to find the same sessions."""
        where = self.url.removeprefix("sqlite:///")
        if where != self.url:
            try:
                if Path(where).resolve() == default_store_path().resolve():
                    return ""
            except OSError:
                pass
        return f" --store {redact(where)}"

    # ----- reading ----------------------------------------------------------------------
    def session(self, session_id: int) -> SessionRow:
        with self.store.engine.connect() as conn:
            return self._session(conn, session_id)

    def load(self, session_id: int) -> tuple[SessionRow, list[StoredStep]]:
        """The session and its steps as of one moment: read in one transaction, so a write another
        process commits between the two reads cannot pair a revision's row with other steps."""
        with self.store.engine.connect() as conn:
            return self._session(conn, session_id), self._steps(conn, session_id)

    def _session(self, conn: Any, session_id: int) -> SessionRow:
        row = None
        if 0 <= session_id <= MAX_INT:  # a larger id is no row (and an OverflowError in sqlite3)
            row = conn.execute(sa.select(ASSIST_SESSIONS).where(ASSIST_SESSIONS.c.id == session_id)).mappings().first()
        if row is None:
            raise AssistError(f"no session {session_id} in {self.url}; `causalplan assist --list{self.option}` shows them")
        return SessionRow.from_db(row)

    def revision(self, session_id: int) -> int | None:
        if not 0 <= session_id <= MAX_INT:
            return None
        with self.store.engine.connect() as conn:
            rev = conn.execute(sa.select(ASSIST_SESSIONS.c.revision).where(ASSIST_SESSIONS.c.id == session_id)).scalar()
        return int(rev) if rev is not None else None

    def sessions(self) -> list[SessionRow]:
        with self.store.engine.connect() as conn:
            rows = conn.execute(sa.select(ASSIST_SESSIONS).order_by(ASSIST_SESSIONS.c.id)).mappings().all()
        return [SessionRow.from_db(r) for r in rows]

    def steps(self, session_id: int) -> list[StoredStep]:
        with self.store.engine.connect() as conn:
            return self._steps(conn, session_id)

    def _steps(self, conn: Any, session_id: int) -> list[StoredStep]:
        q = sa.select(ASSIST_STEPS).where(ASSIST_STEPS.c.session_id == session_id).order_by(ASSIST_STEPS.c.position)
        rows = conn.execute(q).mappings().all()
        return [StoredStep(r["position"], r["answer"], Step.model_validate_json(r["step"])) for r in rows]

    # ----- writing (each one transaction, checked against the revision) ----------------
    def create(self, **fields: Any) -> int:
        now = _now()
        values = {**fields, "status": "ongoing", "steps": 0, "reward": 0, "pending": None, "revision": 0,
                  "created_at": now, "updated_at": now}
        for name in ("planner_options", "planner_settings", "causal_model", "initial_belief"):
            values[name] = json.dumps(values[name], sort_keys=True)
        with self.store._write() as conn:
            result = conn.execute(sa.insert(ASSIST_SESSIONS).values(**values))
            key = result.inserted_primary_key
        assert key is not None
        return int(key[0])

    def _update(self, conn: Any, session_id: int, revision: int, **values: Any) -> int:
        if "pending" in values:
            values["pending"] = json.dumps(values["pending"], sort_keys=True) if values["pending"] is not None else None
        q = (sa.update(ASSIST_SESSIONS)
             .where(ASSIST_SESSIONS.c.id == session_id, ASSIST_SESSIONS.c.revision == revision)
             .values(**values, revision=revision + 1, updated_at=_now()))
        if conn.execute(q).rowcount != 1:
            raise SessionChanged(f"session {session_id} was changed elsewhere meanwhile; it is shown as it is now")
        return revision + 1

    def append_step(self, session_id: int, revision: int, stored: StoredStep, **totals: Any) -> int:
        """Store one answered step with the session's new totals (status, steps, reward); the pending
        suggestion is cleared. Returns the new revision."""
        with self.store._write() as conn:
            rev = self._update(conn, session_id, revision, pending=None, **totals)
            conn.execute(sa.insert(ASSIST_STEPS).values(
                session_id=session_id, position=stored.position, answer=stored.answer,
                step=stored.step.model_dump_json(), created_at=_now(),
            ))
        return rev

    def set_pending(self, session_id: int, revision: int, pending: dict[str, Any] | None) -> int:
        with self.store._write() as conn:
            return self._update(conn, session_id, revision, pending=pending)

    def truncate(self, session_id: int, revision: int, keep: int, pending: dict[str, Any] | None, **totals: Any) -> int:
        """Drop the steps from position ``keep`` on (undo); ``pending`` becomes the suggestion shown."""
        with self.store._write() as conn:
            rev = self._update(conn, session_id, revision, pending=pending, **totals)
            conn.execute(sa.delete(ASSIST_STEPS).where(
                ASSIST_STEPS.c.session_id == session_id, ASSIST_STEPS.c.position >= keep
            ))
        return rev

    def close(self) -> None:
        self.store.close()
