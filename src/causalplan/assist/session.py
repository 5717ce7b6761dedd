"""A planner helping a person: the POMDP played against the person's answers instead of a hidden truth.

The problem is the task's POMDP with an **empty truth** (unknown: the person's object decides)
and no fault; the environment is replaced by the person, who answers each suggested action:

``y`` (yes, it worked)
    troubleshooting: the object works again — the session ends, solved, and that attribute is
    the fault found; assembly: the two parts connect (a true connection found).
``d`` (done; assembly only)
    they connect, and the object is complete: the session ends, solved. It also ends, solved,
    once as many connections were confirmed as the object file lists (only their number is used).
``n`` (no)
    a failed step.
``s`` (skip: the person cannot do it)
    the attribute is not testable: it leaves the belief (the planner observes a failure on it)
    and the step costs nothing; it is stored as a step of kind ``skip``.
``u`` (undo)
    the last answer is taken back: the steps are replayed from the store into a fresh policy
    (the same seed; LLM answers come from the stored steps, so no model is asked again), and
    the step undone is suggested again.

Rewards are the paper's: −1 for each step that does not end the session solved, +(P + n) for
the one that does; skips 0. A planner's wasted suggestion (a repeat or an invalid action,
``llm`` only) is stored as a wasted step without asking (answer ``auto``), as the simulated
environment would score it. The session ends unsolved after A answered steps or when every
attribute was tried or skipped. The maximum reward, for the percentages, counts one fault for
troubleshooting and, for assembly, the connections confirmed (solved) or the object file's number.
"""

from __future__ import annotations

import hashlib
import json
import math
import os
import secrets
import shutil
import tempfile
from collections.abc import Iterator, Sequence
from contextlib import contextmanager
from dataclasses import replace
from functools import cache
from pathlib import Path
from typing import Any

import numpy as np
from pydantic import TypeAdapter

from causalplan.assist.store import AssistError, AssistStore, SessionChanged, SessionRow, StoredStep
from causalplan.errors import CausalplanError, ConfigError
from causalplan.llm.backends.base import LLMRequest, LLMResponse
from causalplan.llm.parsing import parse_answer
from causalplan.objects import CausalModel, ObjectModel, Task, load_object
from causalplan.objects.loader import CATALOGUE, load_object_file
from causalplan.objects.sources import resolve_causal_model
from causalplan.planners.base import Decision, Planner, Policy
from causalplan.planners.record import (
    CausalModelRef,
    DecisionLog,
    EpisodeRecord,
    GreedyLog,
    HybridLog,
    LLMCall,
    LLMLog,
    POMCPLog,
    Step,
    llm_calls,
)
from causalplan.planners.registry import make_planner, planner_info, planners
from causalplan.planners.run import initial_belief, json_value
from causalplan.pomdp.actions import CONNECT, INSPECT, REPLACE, Action, AnyAction, InvalidAction
from causalplan.pomdp.assembly import AssemblyProblem
from causalplan.pomdp.belief import FactoredBelief
from causalplan.pomdp.problem import Environment, Problem, StepOutcome
from causalplan.pomdp.reward import StepKind, basu_step_reward, paper_step_reward
from causalplan.pomdp.troubleshooting import TroubleshootingProblem
from causalplan.redact import redact_json

#: What a person may answer, by key (the words are accepted too).
KEYS = {"y": "yes", "n": "no", "s": "skip", "d": "done", "u": "undo", "w": "why", "q": "quit"}
#: Answers that are steps (stored); the rest are commands.
STEP_ANSWERS = ("y", "n", "s", "d")
AUTO = "auto"
ONGOING, SOLVED, UNSOLVED = "ongoing", "solved", "unsolved"
#: How many attributes "why" and the web page's bar chart show.
TOP = 6

_LOG = TypeAdapter(DecisionLog)


def parse_key(text: str | None) -> str | None:
    """The answer key of a typed line (``y``, ``Yes``, `` n ``...), or None if it is not one."""
    word = (text or "").strip().lower()
    for key, name in KEYS.items():
        if word in (key, name, f"[{key}]"):
            return key
    return None


def assist_problem(obj: ObjectModel, task: Task | str, hcm: CausalModel) -> Problem:
    """The task's POMDP of ``obj`` with no hidden truth: the truth is empty (unknown), the person answers."""
    task = Task(task)
    if task is Task.ASSEMBLY:
        return AssemblyProblem(object=obj, task=task, truth=frozenset(), causal_model=hcm)
    return TroubleshootingProblem(object=obj, task=task, truth=frozenset(), causal_model=hcm, fault=None)


def assist_planners() -> list[str]:
    """The planners that can help a person: every planner not declared ``oracle`` (reading the ground truth)."""
    return [name for name, info in planners().items() if not info.oracle]


def refuse_oracle(planner: str) -> None:
    """A planner that reads the ground truth cannot help a person: a one-line ConfigError."""
    if planner_info(planner).oracle:
        raise ConfigError(
            f"planner {planner!r} needs the hidden ground truth, which a real object does not tell; "
            f"use one of {', '.join(assist_planners())}"
        )


# ----- plain words ----------------------------------------------------------------------------------
def part_words(part: str) -> str:
    return part.replace("_", " ")


def plain_action(action: Action | InvalidAction | str) -> str:
    """``Replace the Lightbulb.``, ``Connect the Cord and the Plug.``, ``Inspect the Cord and the
    Lightbulb where they meet, and correct them if necessary.``"""
    if isinstance(action, str):
        return action
    if isinstance(action, InvalidAction):
        return f"(no valid action: {action.reason})"
    names = [f"the {part_words(p)}" for p in action.parts]
    if action.verb == REPLACE:
        return f"Replace {names[0]}."
    if action.verb == CONNECT:
        return f"Connect {' and '.join(names)}."
    if action.verb == INSPECT:
        return f"Inspect {' and '.join(names)} where they meet, and correct them if necessary."
    return str(action)


def question(task: Task | str) -> str:
    done = " / [d]one (it worked and the object is complete)" if Task(task) is Task.ASSEMBLY else ""
    return f"did it work? [y]es{done} / [n]o / [s]kip (cannot do it) / [u]ndo / [w]hy / [q]uit"


# ----- the object and causal model of a stored session ----------------------------------------------
#: Prefix of the folder an object text is written to while it is loaded (``causalplan-assist-PID-…``).
OBJECTS_DIR_PREFIX = "causalplan-assist-"


@cache
def _objects_dir() -> Path:
    """This process's folder for object texts being loaded; the folders of processes gone are removed first."""
    clean_objects_dirs()
    return Path(tempfile.mkdtemp(prefix=f"{OBJECTS_DIR_PREFIX}{os.getpid()}-"))


def clean_objects_dirs(root: str | Path | None = None) -> int:
    """Remove the object-text folders (:data:`OBJECTS_DIR_PREFIX`) that no live process owns — left by a
    process that was killed, or by versions that kept every upload; how many were removed."""
    removed = 0
    for folder in Path(root or tempfile.gettempdir()).glob(f"{OBJECTS_DIR_PREFIX}*"):
        owner = folder.name.removeprefix(OBJECTS_DIR_PREFIX).partition("-")[0]
        if owner.isdigit() and _alive(int(owner)):
            continue  # this process's, or another live server's
        try:
            if folder.is_dir() and not folder.is_symlink() and folder.stat().st_uid == os.getuid():
                shutil.rmtree(folder, ignore_errors=True)
                removed += 1
        except OSError:
            pass
    return removed


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except (PermissionError, OverflowError, ValueError):
        return pid > 0
    return True


def object_from_text(text: str, name: str) -> ObjectModel:
    """An object from its file's text (an upload, a stored session), checked as the CLI checks a file;
    errors name ``name``, not the temporary file. The file exists only while it is read: a rejected
    upload leaves nothing on disk, and the folder holds at most the texts being loaded at the moment."""
    digest = hashlib.sha256(text.encode("utf-8", "surrogatepass")).hexdigest()[:16]
    safe = "".join(c if c.isalnum() or c in "._-" else "_" for c in Path(name).name)[:60] or "object.yaml"
    if not safe.lower().endswith((".yaml", ".yml")):
        safe += ".yaml"
    folder = Path(tempfile.mkdtemp(prefix=f"{digest}-", dir=_objects_dir()))  # one per load: concurrent loads apart
    path = folder / safe
    try:
        path.write_text(text, encoding="utf-8", errors="surrogatepass")
        return load_object_file(path)
    except AssistError:
        raise
    except Exception as exc:
        if hasattr(exc, "args") and exc.args and isinstance(exc.args[0], str) and str(path) in exc.args[0]:
            exc.args = (exc.args[0].replace(str(path), name), *exc.args[1:])
        raise
    finally:
        shutil.rmtree(folder, ignore_errors=True)


def _session_object(row: SessionRow) -> ObjectModel:
    if row.object_yaml is None:
        return load_object(row.object_source)
    return object_from_text(row.object_yaml, row.object_source)


def _causal_model_json(hcm: CausalModel) -> dict[str, Any]:
    return {"name": hcm.name, "source": str(hcm.source), "attributes": sorted(a.label for a in hcm.attributes)}


def _causal_model(obj: ObjectModel, task: Task, data: dict[str, Any]) -> CausalModel:
    attrs = [obj.parse_attribute(label) for label in data.get("attributes", [])]
    return CausalModel.from_attributes(str(data.get("name", "")), task, attrs, source=str(data.get("source", "")))


def _settings(planner: Planner) -> dict[str, Any]:
    """The planner's settings as stored with the session (credentials redacted, as the episodes' are)."""
    value: dict[str, Any] = redact_json(json.loads(json.dumps(planner.settings(), default=json_value)))
    return value


def create_session(
    store: AssistStore,
    obj: ObjectModel | str,
    task: Task | str,
    planner: str = "llm+hcm",
    options: dict[str, Any] | None = None,
    causal_model: str = "expert",
    seed: int | None = None,
    *,
    object_text: str | None = None,
    object_source: str | None = None,
) -> AssistSession:
    """Start a session: ``obj`` is a catalogue name, a file path or a loaded object (then give
    ``object_text``, its file's text, unless it is from the catalogue). Checks everything first."""
    task = Task(task)
    refuse_oracle(planner)
    options = dict(options or {})
    if isinstance(obj, str):
        source = obj
        loaded = load_object(obj)
        if obj not in CATALOGUE:
            object_text = Path(obj).read_text(encoding="utf-8")
            source = str(Path(obj).resolve())
        obj = loaded
    else:
        source = object_source or obj.name
    if object_text is None and obj.name not in CATALOGUE:
        raise ConfigError(f"object {obj.name!r} is not from the catalogue: give its file's text")
    seed = secrets.randbelow(2**31) if seed is None else int(seed)
    hcm = resolve_causal_model(obj, task, causal_model, seed=seed)
    built = make_planner(planner, **options)
    problem = assist_problem(obj, task, hcm)
    policy = built.start(problem, np.random.default_rng(seed))
    session_id = store.create(
        object=obj.name, object_source=source if object_text is not None else obj.name, object_yaml=object_text,
        task=str(task), planner=planner, planner_options=json.loads(json.dumps(options, default=json_value)),
        planner_settings=_settings(built), causal_model=_causal_model_json(hcm), initial_belief=initial_belief(policy),
        seed=seed,
    )
    return AssistSession(store, session_id, planner=built)


# ----- replaying stored LLM answers -----------------------------------------------------------------
class ReplayBackend:
    """Serves the stored LLM answers of a session's steps in order (undo, resume): no model is asked."""

    name = "replay"

    def __init__(self, calls: Sequence[LLMCall]):
        self.calls = list(calls)

    def generate(self, request: LLMRequest) -> LLMResponse:
        if not self.calls:
            raise AssistError("cannot replay the session: a step asks for an LLM answer that was not stored")
        c = self.calls.pop(0)
        p = c.mean_token_probability
        logprobs = None if p is None else ((math.log(p) if p > 0 else -math.inf),)
        return LLMResponse(
            text=c.raw, prompt_tokens=c.prompt_tokens, completion_tokens=c.completion_tokens,
            cached_prompt_tokens=c.cached_prompt_tokens, latency_s=c.latency_s, token_logprobs=logprobs,
            finish_reason=c.finish_reason, response_format=c.response_format, cache_hit=c.cache_hit,
        )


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
        self.obj = _session_object(row)
        self.task = Task(row.task)
        self.hcm = _causal_model(self.obj, self.task, row.causal_model)
        self.problem = assist_problem(self.obj, self.task, self.hcm)
        if self.planner is None:
            self.planner = make_planner(row.planner, **row.planner_options)
        pending = _LOG.validate_python(row.pending["info"]) if row.pending else None
        calls = [c for s in stored for c in llm_calls(s.step.info)] + (llm_calls(pending) if pending is not None else [])
        rng = np.random.default_rng(row.seed)
        self.env = Environment(self.problem)
        self.found: list[str] = []
        self.skipped: list[str] = []
        self.steps: list[StoredStep] = []
        self.n_answered = 0  # steps that count (not skips)
        self.pending: Decision | None = None
        self.solved = False
        with self._replaying(calls):
            self.policy: Policy = self.planner.start(self.problem, rng)
            for s in stored:
                decision = self.policy.decide([x.step for x in self.steps])
                if str(decision.action) != s.step.action:
                    raise AssistError(
                        f"session {self.id} cannot be replayed: step {s.position + 1} was {s.step.action}, "
                        f"the planner now gives {decision.action} (another version of causalplan?)"
                    )
                self._apply(decision, s.answer)
            if row.pending is not None and self.status == ONGOING:
                decision = self.policy.decide([x.step for x in self.steps])
                if str(decision.action) == row.pending["action"]:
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
        if self.n_answered >= self.problem.step_limit or len(self.env.tried) >= len(self.problem.attributes):
            return UNSOLVED
        return ONGOING

    @property
    def reward(self) -> int:
        return sum(s.step.reward for s in self.steps)

    @property
    def revision(self) -> int:
        return self.row.revision

    @property
    def belief(self) -> FactoredBelief | None:
        belief = getattr(self.policy, "belief", None)
        return belief if isinstance(belief, FactoredBelief) else None

    def top_belief(self, n: int = TOP) -> list[tuple[str, float]]:
        """The ``n`` attributes of highest belief now (none for planners without a factored belief)."""
        belief = self.belief
        if belief is None:
            return []
        items = sorted(belief.as_dict().items(), key=lambda kv: -kv[1])
        return items[:n]

    # ----- playing --------------------------------------------------------------------
    def _apply(self, decision: Decision, answer: str) -> Step:
        """Score ``answer`` to ``decision``, tell the policy, and add the step (in memory)."""
        action: AnyAction = decision.action
        attr = action.attribute
        p = self.problem
        kind = self.env.kind_of(action)
        terminal = observation = False
        if answer == "s":
            if attr is None or kind != StepKind.NEW:
                raise AssistError("only an action not tried yet can be skipped")
            reward = basu = 0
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
        session is over. A wasted suggestion (repeat, invalid) is stored as a wasted step first."""
        while self.pending is None and self.status == ONGOING:
            decision = self.policy.decide([x.step for x in self.steps])
            if self.env.kind_of(decision.action) != StepKind.NEW:
                self._apply(decision, AUTO)
                self._write_step(self.steps[-1])
                continue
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

    # ----- explaining -----------------------------------------------------------------
    def _llm_suggestion(self, call: LLMCall) -> str:
        """The LLM's suggestion in plain words, quoted (``"Replace the Backplate"``), or as it named it."""
        parsed = parse_answer(call.raw, self.problem, set())
        if isinstance(parsed.action, Action):
            return f'"{plain_action(parsed.action).rstrip(".")}"'
        return call.named or call.parsed_action

    def _llm_reason(self, call: LLMCall) -> str | None:
        parsed = parse_answer(call.raw, self.problem, set())
        return parsed.reasoning.strip() if parsed.reasoning else None

    def reason(self, decision: Decision | None = None, *, belief: bool = True) -> list[str]:
        """Why the planner suggests ``decision`` (the pending one): short lines, plain words; the last
        one the belief of the top attributes (unless ``belief=False``: the web page draws it)."""
        decision = decision or self.pending
        if decision is None:
            return []
        info = decision.info
        lines: list[str] = []
        if isinstance(info, HybridLog):
            suggested = self._llm_suggestion(info.llm)
            if info.case == 3:
                lines.append(f"The LLM suggested {suggested}, and the causal model agrees (case 3).")
            elif info.case == 2 and info.update is not None:
                u = info.update
                lines.append(f"The LLM suggested {suggested}, which the causal model does not mark (case 2): its belief "
                             f"rose from {u.before:.2f} to {u.after:.2f}, and the attribute of highest belief is suggested.")
            else:
                what = (f"suggested {suggested}, which was tried already" if info.llm.status == "repeat"
                        else f"gave no usable action ({str(info.llm.status).replace('_', ' ')})")
                lines.append(f"The LLM {what} (case 1): the attribute of highest belief is suggested.")
        elif isinstance(info, LLMLog):
            lines.append(f"The LLM suggested {self._llm_suggestion(info.llm)}.")
        elif isinstance(info, GreedyLog):
            lines.append(f"It has the highest belief left ({info.belief:.2f}).")
        elif isinstance(info, POMCPLog):
            if info.random:
                lines.append("POMCP ran out of particles: an untried action, uniformly.")
            else:
                value = f"{info.value:.2f}" if info.value is not None else "?"
                lines.append(f"POMCP's best action: value {value} after {info.visits} visits ({info.particles} particles).")
        else:
            lines.append("Chosen uniformly among the actions not tried yet." if self.row.planner == "random"
                         else f"The {self.row.planner} planner's choice.")
        for call in llm_calls(info):
            why = self._llm_reason(call)
            if why:
                lines.append(f"The LLM's reason: {why}")
        top = self.top_belief() if belief else []
        if top:
            lines.append("Belief: " + ", ".join(f"{k} {v:.2f}" for k, v in top))
        return lines

    def explain(self, decision: Decision | None = None) -> list[str]:
        """The longer explanation (``why``): the short one, the whole belief, the LLM's raw answer."""
        decision = decision or self.pending
        lines = self.reason(decision)
        belief = self.belief
        if belief is not None:
            lines.append("The whole belief (the chance that each attribute is "
                         + ("the fault" if self.task is Task.TROUBLESHOOTING else "a true connection") + "):")
            lines += [f"  {k:<40} {v:.3f}" for k, v in sorted(belief.as_dict().items(), key=lambda kv: -kv[1])]
        if decision is not None:
            for call in llm_calls(decision.info):
                lines.append(f"The LLM's answer, as it came ({call.status}, {call.prompt_tokens} prompt + "
                             f"{call.completion_tokens} completion tokens{', cached' if call.cache_hit else ''}):")
                lines.append("  " + (call.raw.strip() or "(empty)"))
            lines.append(f"Action: {decision.action}")
        if self.skipped:
            lines.append("Skipped (cannot be done): " + ", ".join(self.skipped))
        return lines

    # ----- summaries ------------------------------------------------------------------
    def summary(self) -> str:
        """``Solved in 4 steps: the fault was Backplate. Reward 7 / 10 (70.0 %).``"""
        record = self.record()
        n = self.n_answered
        steps = f"{n} step{'s' * (n != 1)}"
        if self.status == SOLVED:
            what = f"the fault was {record.fault}" if self.task is Task.TROUBLESHOOTING else "the object is assembled"
            head = f"Solved in {steps}: {what}."
        elif self.status == UNSOLVED:
            head = f"No suggestion left after {steps}: not solved."
        else:
            head = f"Ongoing: {steps} so far."
        return f"{head} Reward {record.reward} / {record.max_reward} ({record.reward_pct:.1f} %)."

    def history(self) -> list[tuple[int, str, str, int]]:
        """Each stored step: its number, the action in plain words, the answer in words, its reward."""
        out = []
        for s in self.steps:
            action = plain_action(self._action(s.step))
            answer = "wasted (not asked)" if s.answer == AUTO else KEYS.get(s.answer, s.answer)
            out.append((s.step.step, action, answer, s.step.reward))
        return out

    def _action(self, step: Step) -> Action | str:
        if step.attribute is None or step.kind == StepKind.INVALID:
            return step.action
        return self.problem.action_for(self.obj.parse_attribute(step.attribute))

    # ----- the record -----------------------------------------------------------------
    def record(self) -> EpisodeRecord:
        return session_record(self.row, self.steps, self.obj, status=self.status)


def session_record(row: SessionRow, steps: Sequence[StoredStep], obj: ObjectModel | None = None, *,
                   status: str | None = None) -> EpisodeRecord:
    """A session as an episode record of kind ``assist`` (for the report and ``--list``)."""
    obj = obj or _session_object(row)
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
