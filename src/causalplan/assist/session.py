"""A planner helping a person: the POMDP played against the person's answers instead of a hidden truth.

The problem is the task's POMDP with an **empty truth** (unknown: the person's object decides)
and no fault; the environment is replaced by the person, who answers each suggested action:

``y`` (yes, it worked)
    troubleshooting: the object works again — the session ends, solved, and that attribute is
    the fault found; assembly: the two parts connect (a true connection found).
``d`` (done; assembly only)
    they connect, and the object is complete: the session ends, solved. It also ends, solved,
    once as many connections were confirmed as the object file lists (only their number is used).
    While connections the causal model expects are left, the terminal and the web page ask to
    confirm first (:meth:`AssistSession.expected_left`), and the summary names them.
``n`` (no)
    a failed step.
``s`` (skip: not now)
    the attribute leaves the belief (the planner observes a failure on it) and the step costs
    nothing; it is stored as a step of kind ``skip``. It is **offered again** once nothing more
    likely is left (every untried attribute's belief is below the one it had when skipped; for a
    planner without a belief, when nothing untried is left), before the session may end unsolved.
    Skipped again, it is **set aside**: not offered a third time, but not ruled out either — the likely
    causes keep listing it (at its belief when first skipped, marked), so the others' shares do not jump
    as if it had been ruled out; the summary lists what was skipped.
``u`` (undo)
    the last answer is taken back: the steps are replayed from the store into a fresh policy
    (the same seed; LLM answers come from the stored steps, so no model is asked again), and
    the step undone is suggested again.

Rewards are the paper's: −1 for each step that does not end the session solved, +(P + n) for
the one that does; skips 0. **No hidden steps**: a planner's suggestion that repeats a tried
action or names no valid one (``llm``) is never scored on the person's behalf: the step shown is
the causal model's most likely untried action instead (the greedy choice on the planner's belief,
or on the causal model's prior for a planner without one), the planner is told that action's
outcome, and the reason says so. Sessions stored before this rule kept such steps as wasted
(answer ``auto``); they replay as they were. The session ends unsolved after A answered steps or
when every attribute was tried (or skipped twice). The maximum reward, for the percentages, counts
one fault for troubleshooting and, for assembly, the connections confirmed (solved) or the object
file's number.
"""

from __future__ import annotations

from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import replace
from typing import Any

import numpy as np
from pydantic import TypeAdapter

from causalplan.assist import explain as words_of
from causalplan.assist.loading import assist_problem, causal_model_from_json, object_from_text, session_object
from causalplan.assist.record import (
    AUTO,
    OFFERED_AGAIN,
    ONGOING,
    SOLVED,
    UNSOLVED,
    offered_again,
    session_record,
    session_rows,
)
from causalplan.assist.replay import ReplayBackend
from causalplan.assist.store import AssistError, AssistStore, SessionChanged, StoredStep
from causalplan.assist.why import why_lines
from causalplan.assist.words import KEYS, SET_ASIDE, SKIPPED, STEP_ANSWERS, TOP, parse_key, plain_action, question
from causalplan.objects import Attribute, Task
from causalplan.planners.base import Decision, Planner, Policy
from causalplan.planners.record import DecisionLog, EpisodeRecord, ExtraLog, LLMCall, Step, llm_calls
from causalplan.planners.registry import make_planner
from causalplan.pomdp.actions import AnyAction
from causalplan.pomdp.belief import TIE_TOLERANCE, FactoredBelief
from causalplan.pomdp.problem import Environment, StepOutcome
from causalplan.pomdp.reward import StepKind, basu_step_reward, paper_step_reward

_LOG = TypeAdapter(DecisionLog)

__all__ = [  # the names other modules took from here before it was split into modules of one job each
    "AUTO", "KEYS", "OFFERED_AGAIN", "ONGOING", "SOLVED", "STEP_ANSWERS", "TOP", "UNSOLVED", "AssistSession",
    "ReplayBackend", "assist_problem", "object_from_text", "parse_key", "plain_action", "question",
    "session_record", "session_rows",
]


def _pending_json(decision: Decision) -> dict[str, Any]:
    attr = decision.action.attribute
    return {"action": str(decision.action), "attribute": attr.label if attr is not None else None,
            "info": decision.info.model_dump(mode="json")}


# ----- the session ----------------------------------------------------------------------------------
class AssistSession:
    """One stored session, rebuilt by replaying its steps; :meth:`suggest` and :meth:`answer` play it on."""

    def __init__(self, store: AssistStore, session_id: int, *, planner: Planner | None = None):
        self.store = store
        self.id = session_id
        self.planner: Planner | None = planner
        self.reload()

    # ----- state ----------------------------------------------------------------------
    def reload(self) -> None:
        """Read the session from the store and rebuild the policy by replaying its steps."""
        row, stored = self.store.load(self.id)
        self.row = row
        self.obj = session_object(row)
        self.task = Task(row.task)
        self.hcm = causal_model_from_json(self.obj, self.task, row.causal_model)
        self.problem = assist_problem(self.obj, self.task, self.hcm)
        if self.planner is None:
            self.planner = make_planner(row.planner, **row.planner_options)
        pending = _LOG.validate_python(row.pending["info"]) if row.pending else None
        calls = [c for s in stored for c in llm_calls(s.step.info)] + (llm_calls(pending) if pending is not None else [])
        rng = np.random.default_rng(row.seed)
        self.env = Environment(self.problem)
        self.found: list[str] = []
        self.skipped: list[str] = []  # every skip, in order (one skipped twice is listed once)
        self.deferred: dict[str, float] = {}  # skipped, to be offered again: label -> its belief when skipped
        self.set_aside: dict[str, float] = {}  # skipped twice (not offered again, not ruled out): label -> belief
        self.steps: list[StoredStep] = []
        self.n_answered = 0  # steps that count (not skips)
        self.pending: Decision | None = None
        self.solved = False
        with self._replaying(calls):
            self.policy: Policy = self.planner.start(self.problem, rng)
            for s in stored:
                decision = self._next(legacy=s.answer == AUTO, expect=s.step.action)
                if decision is None or str(decision.action) != s.step.action:
                    raise AssistError(
                        f"session {self.id} cannot be replayed: step {s.position + 1} was {s.step.action}, "
                        f"the planner now gives {decision.action if decision else 'nothing'} (another version of causalplan?)"
                    )
                self._apply(decision, s.answer)
            if row.pending is not None and self.status == ONGOING:
                decision = self._next()
                if decision is not None and str(decision.action) == row.pending["action"]:
                    self.pending = decision
                else:  # cannot happen with the same code; suggest afresh
                    raise AssistError(f"session {self.id} cannot be replayed: its pending suggestion changed")

    def refresh(self) -> bool:
        """Reload if the store holds a newer revision (written by another process); True if it did."""
        if self.store.revision(self.id) != self.row.revision:
            self.reload()
            return True
        return False

    @contextmanager
    def _replaying(self, calls: list[LLMCall]) -> Iterator[None]:
        backend = getattr(self.planner, "backend", None)
        if backend is None or not calls:
            yield
            return
        self.planner.backend = ReplayBackend(calls)  # type: ignore[union-attr]
        try:
            yield
        finally:
            self.planner.backend = backend  # type: ignore[union-attr]

    @property
    def status(self) -> str:
        if self.solved:
            return SOLVED
        if self.n_answered >= self.problem.step_limit:
            return UNSOLVED
        if len(self.env.tried) >= len(self.problem.attributes) and not self.deferred:
            return UNSOLVED
        return ONGOING

    @property
    def reward(self) -> int:
        return sum(s.step.reward for s in self.steps)

    @property
    def revision(self) -> int:
        return self.row.revision

    @property
    def step_number(self) -> int:
        """The number the next step is shown with (skips count, so the numbers never repeat)."""
        return len(self.steps) + 1

    @property
    def needs_planning(self) -> bool:
        """True when :meth:`suggest` would ask the planner (the slow part: an LLM call, a search)."""
        return self.pending is None and self.status == ONGOING

    @property
    def belief(self) -> FactoredBelief | None:
        belief = getattr(self.policy, "belief", None)
        return belief if isinstance(belief, FactoredBelief) else None

    def untried(self) -> list[Attribute]:
        return [a for a in self.problem.attributes if a not in self.env.tried]

    def chances(self) -> list[tuple[str, float]]:
        """The attributes not ruled out and how likely each is: the untried ones (the planner's belief;
        for a planner without one, the causal model's prior), in attribute order, then the skipped ones
        — to be offered again, then set aside — at their belief when skipped: a skip rules nothing out."""
        belief = self.belief
        if belief is None:
            alpha = float(self.row.planner_settings.get("alpha", 0.9) or 0.9)
            belief = FactoredBelief.from_hcm(self.untried(), self.hcm.attributes, alpha)
        return list(belief.as_dict().items()) + list(self.deferred.items()) + list(self.set_aside.items())

    def skip_marks(self) -> dict[str, str]:
        """The word shown after a skipped cause in the likely causes: ``skipped for now`` (offered again
        later) or ``skipped twice`` (set aside: not offered again)."""
        return {**{k: SKIPPED for k in self.deferred}, **{k: SET_ASIDE for k in self.set_aside}}

    def top_belief(self, n: int = TOP) -> list[tuple[str, float]]:
        """The ``n`` attributes of highest belief now (none for planners without a factored belief)."""
        belief = self.belief
        if belief is None:
            return []
        return sorted(belief.as_dict().items(), key=lambda kv: -kv[1])[:n]

    # ----- what comes next ------------------------------------------------------------
    def _next(self, *, legacy: bool = False, expect: str | None = None) -> Decision | None:
        """The next step to show: a skipped step due again, else the planner's decision — a repeat or
        an invalid action replaced by the causal model's most likely untried one. Replaying, ``expect``
        is the stored step's action and ``legacy`` marks a stored wasted step: a session stored before
        these rules replays as it was (its skips are then not offered again)."""
        if self.status != ONGOING:
            return None
        again = self._due_again()
        if again is not None:
            offer = Decision(self.problem.action_for(again),
                             ExtraLog(values={"assist": OFFERED_AGAIN, "skipped": again.label}))
            if expect is None or str(offer.action) == expect:
                return offer
            self.set_aside.update(self.deferred)  # stored before skips were offered again: they stay skipped, as then
            self.deferred.clear()
        decision = self.policy.decide([x.step for x in self.steps])
        if legacy or self.env.kind_of(decision.action) == StepKind.NEW:
            return decision
        return Decision(self.problem.action_for(self._most_likely_untried()), decision.info)

    def _due_again(self) -> Attribute | None:
        """A skipped attribute to offer again: once nothing untried is more likely than it was."""
        if not self.deferred:
            return None
        label = max(self.deferred, key=lambda k: self.deferred[k])  # ties: the first skipped
        untried = self.untried()
        if untried:
            belief = self.belief
            if belief is None:
                return None
            best = max((belief[a] for a in untried if a in belief), default=0.0)
            if best >= self.deferred[label] - TIE_TOLERANCE:
                return None
        return self.obj.parse_attribute(label)

    def _most_likely_untried(self) -> Attribute:
        """Greedy on the belief (ties: the first), or on the causal model's prior without a belief."""
        ranked = dict(self.chances())  # the untried (the skipped are in env.tried)
        untried = self.untried()
        return max(untried, key=lambda a: (ranked.get(a.label, 0.0), -untried.index(a)))

    def expected_left(self) -> list[str]:
        """Assembly: the untried connections the causal model still expects (belief ≥ ½), most likely
        first — what "done" leaves behind."""
        if self.task is not Task.ASSEMBLY:
            return []
        pending = self.pending.action.attribute if self.pending is not None else None
        left = [(k, v) for k, v in self.chances() if v >= 0.5 and (pending is None or k != pending.label)]
        return [k for k, _ in sorted(left, key=lambda kv: -kv[1])]

    # ----- playing --------------------------------------------------------------------
    def _apply(self, decision: Decision, answer: str) -> Step:
        """Score ``answer`` to ``decision``, tell the policy, and add the step (in memory)."""
        action: AnyAction = decision.action
        attr = action.attribute
        p = self.problem
        again = offered_again(decision.info)
        kind = StepKind.NEW if again else self.env.kind_of(action)
        terminal = observation = False
        if answer == "s":
            if attr is None or kind != StepKind.NEW:
                raise AssistError("only an action not tried yet can be skipped")
            reward = basu = 0
            if again:  # skipped twice: set aside (not offered again, still listed)
                self.set_aside[attr.label] = self.deferred.pop(attr.label, 0.0)
            else:
                self.deferred[attr.label] = dict(self.chances()).get(attr.label, 0.0)  # before it leaves B
                self.env.tried.add(attr)
                self.skipped.append(attr.label)
            outcome = StepOutcome(observation=False, kind=StepKind.NEW, terminal=False, truncated=False, reward=0,
                                  basu_reward=0)
            kind = StepKind.SKIP
        else:
            if answer == AUTO:
                if kind == StepKind.NEW:
                    raise AssistError("a new action is answered by the person, not recorded automatically")
            else:
                if kind != StepKind.NEW or attr is None:
                    raise AssistError(f"{action} cannot be answered (it is a {kind} action)")
                self.env.tried.add(attr)
                if again:
                    self.deferred.pop(attr.label, None)
                observation = answer in ("y", "d")
                if observation:
                    self.found.append(attr.label)
                    terminal = (p.task is Task.TROUBLESHOOTING or answer == "d"
                                or len(self.found) >= len(self.obj.connections))
            self.n_answered += 1
            truncated = not terminal and self.n_answered >= p.step_limit
            reward = paper_step_reward(terminal, p.terminal_bonus)
            basu = basu_step_reward(kind, terminal, p.n_actions)
            outcome = StepOutcome(observation=observation, kind=kind, terminal=terminal, truncated=truncated,
                                  reward=reward, basu_reward=basu)
        if not again:  # the planner saw this attribute's first (skip) outcome already
            self.policy.observe(decision, outcome)
        step = Step(step=len(self.steps) + 1, action=str(action), attribute=attr.label if attr is not None else None,
                    kind=kind, observation=observation, reward=reward, basu_reward=basu, info=decision.info)
        self.steps.append(StoredStep(len(self.steps), answer, step))
        self.solved = self.solved or terminal
        return step

    def _write_step(self, stored: StoredStep) -> None:
        try:
            rev = self.store.append_step(
                self.id, self.row.revision, stored, status=self.status, steps=self.n_answered, reward=self.reward,
            )
        except SessionChanged:
            self.reload()
            raise
        self.row = replace(self.row, revision=rev, status=self.status, steps=self.n_answered, reward=self.reward)

    def suggest(self) -> Decision | None:
        """The action to suggest now (asks the planner once, stores it as pending), or None when the
        session is over."""
        if self.pending is None and self.status == ONGOING:
            decision = self._next()
            if decision is None:
                return None
            try:
                rev = self.store.set_pending(self.id, self.row.revision, _pending_json(decision))
            except SessionChanged:
                self.reload()
                raise
            self.row = replace(self.row, revision=rev)
            self.pending = decision
        return self.pending

    def answer(self, key: str, *, revision: int | None = None) -> Step | None:
        """Apply a step answer (``y``, ``n``, ``s``, ``d``) to the pending suggestion and store it, or
        ``u`` (undo). ``revision``: the revision the answer was given on (the web page's), checked."""
        if revision is not None and revision != self.row.revision:
            raise SessionChanged(f"session {self.id} changed since that page was shown; it is shown as it is now")
        if key == "u":
            self.undo()
            return None
        if key not in STEP_ANSWERS:
            raise AssistError(f"{key!r} is not an answer; use one of y, n, s, d, u")
        if self.pending is None:
            self.suggest()
        if self.pending is None:
            raise AssistError(f"session {self.id} is over ({self.status}); [u]ndo takes back the last answer")
        if key == "d" and self.task is Task.TROUBLESHOOTING:
            key = "y"
        decision, self.pending = self.pending, None
        step = self._apply(decision, key)
        self._write_step(self.steps[-1])
        return step

    def undo(self) -> None:
        """Take back the last answer (and the wasted steps after it); its suggestion is shown again."""
        answered = [s for s in self.steps if s.answer != AUTO]
        if not answered:
            raise AssistError("nothing to undo")
        last = answered[-1]
        pending = {"action": last.step.action, "attribute": last.step.attribute,
                   "info": last.step.info.model_dump(mode="json")}
        kept = self.steps[: last.position]
        try:
            self.store.truncate(
                self.id, self.row.revision, last.position, pending, status=ONGOING,
                steps=sum(1 for s in kept if s.answer != "s"), reward=sum(s.step.reward for s in kept),
            )
        finally:
            self.reload()

    # ----- words ----------------------------------------------------------------------
    def reason(self, decision: Decision | None = None, *, explain: bool = False, likely: bool = True) -> list[str]:
        """Why ``decision`` (the pending one) is suggested: plain lines (:mod:`causalplan.assist.explain`)."""
        return words_of.reason_lines(self, decision or self.pending, explain=explain, likely=likely)

    def why(self, decision: Decision | None = None, *, repeat: bool = True) -> list[str]:
        """The plain answer to "why this step?" (``w``, the web page's "Why this step?"; :mod:`causalplan.assist.why`)."""
        return why_lines(self, decision or self.pending, repeat=repeat)

    def explain(self, decision: Decision | None = None) -> list[str]:
        """The step in the planner's own terms (``m`` after a why, ``--explain``, the web page's details)."""
        return words_of.explain_lines(self, decision or self.pending)

    def summary(self, *, explain: bool = False) -> str:
        return words_of.summary(self, explain=explain)

    def history(self) -> list[tuple[int, str, str, int]]:
        return words_of.history(self)

    # ----- the record -----------------------------------------------------------------
    def record(self) -> EpisodeRecord:
        return session_record(self.row, self.steps, self.obj, status=self.status)
