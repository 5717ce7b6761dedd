"""The one typed episode record: from the episode loop to the store, ``run --json``, the report
and the decision-log renderers.

This module replaces the untyped dicts of earlier versions (``pomdp/trajectory.py``'s
``to_record``, the store row built in ``experiments/episode.py`` and the report's reads); the
record lives beside the planners because a step's decision log is the planners' vocabulary.

- :class:`Step` — one executed step; ``info`` is its typed decision log, one of
  :class:`NoLog` (oracle, random), :class:`GreedyLog`, :class:`POMCPLog`, :class:`LLMLog`
  (``llm``), :class:`HybridLog` (``llm+hcm``) or :class:`ExtraLog` (a third-party planner's
  mapping), told apart by ``type``. An LLM call is an :class:`LLMCall`.
- :class:`EpisodeRecord` — what :func:`~causalplan.planners.run.run_episode` returns and what
  the store keeps: what was played (object, task, fault, causal model, planner, its settings,
  seed), the steps, the totals in both reward units, time, tokens, and, for grid episodes,
  the identity in the experiment and the provenance. Its JSON form (:meth:`EpisodeRecord.to_json`,
  printed by ``causalplan run --json``) uses the Python names — ``n_steps`` the count, ``steps`` the
  list — plus both percents. The store row (:meth:`EpisodeRecord.to_row`) names two columns otherwise
  (:data:`ROW_ALIASES`: column ``steps`` is ``n_steps``, column ``trajectory`` is ``steps``);
  :meth:`EpisodeRecord.from_row` reads either form.

Beliefs are stored as changes, not copies: a planner with a factored belief (greedy,
``llm+hcm``) records the prior once per episode (``EpisodeRecord.initial_belief``) and per
step only the case-2 update (:class:`BeliefUpdate`, ``attribute: before → after``) and the
attribute filtered after acting (:class:`BeliefChange`). :func:`replay_beliefs` rebuilds B
before and after every step's update (what earlier versions stored as ``belief_before`` /
``belief_after``). Stores written before this format are converted by the store migration
``m003_typed_records``.

Room for what comes next, as typed fields: the causal model's id and attribute digest go in
:class:`CausalModelRef`; an episode kind (simulated / ``assist``) on :class:`EpisodeRecord`.
Each answer's failure class is :attr:`LLMCall.failure` (:class:`~causalplan.llm.parsing.FailureClass`),
and a step that drew several answers (``samples: k``) lists them all in ``samples`` beside ``llm``.
"""

from __future__ import annotations

import json
from collections.abc import Iterator, Mapping, Sequence
from typing import Annotated, Any, Literal, NamedTuple

from pydantic import BaseModel, ConfigDict, Field, model_validator

from causalplan.llm.meter import Spend
from causalplan.llm.parsing import FailureClass, failure_class
from causalplan.pomdp.reward import StepKind, percent

BetaSource = Literal["fixed", "logprobs", "fallback"]


class _Model(BaseModel):
    model_config = ConfigDict(frozen=True, extra="forbid")


# ----- decision logs --------------------------------------------------------------------
class LLMCall(_Model):
    """One LLM call of a step: the answer, what parsing made of it, its cost, and β from it."""

    raw: str  # the answer text as returned
    parsed_action: str  # the parsed action, or the invalid-action placeholder
    named: str | None = None  # the action as the answer named it (``Replace(Socket)``), if any
    prompt_tokens: int = 0
    completion_tokens: int = 0
    cached_prompt_tokens: int | None = None  # prompt tokens served from a KV/prompt cache
    reasoning_tokens: int | None = None  # a reasoning model's hidden reasoning, part of completion_tokens
    usage_estimated: bool = False  # the server reported no usable counts: the tokens are counted (llm/tokens.py)
    latency_s: float = 0.0
    cache_hit: bool = False  # served by the response cache (or by an identical request in flight): nothing paid
    cost_usd: float | None = None  # USD paid for this call (0 for a hit or a free backend; None: no price known)
    attempts: int = 1  # attempts the call took (retries after faults: attempts − 1)
    rate_limited: int = 0  # attempts the server refused with HTTP 429
    server_model: str | None = None  # the model the server says answered
    system_fingerprint: str | None = None  # the server's fingerprint of its configuration, if it sends one
    beta: float  # β used for the case-2 update
    beta_source: BetaSource  # fixed | logprobs | fallback (logprobs asked for, none returned)
    mean_token_probability: float | None = None
    response_format: str = "none"  # json_schema | json_object_schema | json_object | none
    sample_index: int = 0
    finish_reason: str | None = None  # stop | length | ..., as the backend reported it
    # what the answer was worth as a step (llm/parsing.py FailureClass), fixed when it was parsed;
    # records stored before the field derive it from their ``status`` (and the hybrid's case, HybridLog)
    failure: FailureClass
    reasoning: str | None = None  # the reason text the answer gave, as parsed

    @model_validator(mode="before")
    @classmethod
    def _derive_failure(cls, data: Any) -> Any:
        """A call stored before :class:`FailureClass` was the one class names its parse by the parser's
        older word (``status``: ``ok``, ``unknown_part``…): read it as the class, then drop it."""
        if isinstance(data, dict) and "status" in data:
            data = dict(data)
            status = data.pop("status")
            if data.get("failure") is None:
                found = _STORED_STATUS.get(str(status), status)
                data["failure"] = failure_class(found, data.get("raw"), data.get("finish_reason"))
        return data


#: The parser's words for an answer in records stored before FailureClass was the one class
#: (``LLMCall.status``), as classes; ``unparseable`` may become ``empty`` (failure_class).
_STORED_STATUS = {
    "ok": FailureClass.OK_NEW, "repeat": FailureClass.REPEAT, "unparseable": FailureClass.UNPARSEABLE,
    "unknown_part": FailureClass.HALLUCINATED_PART, "wrong_arity": FailureClass.WRONG_ARITY,
    "wrong_verb": FailureClass.WRONG_VERB, "truncated": FailureClass.TRUNCATED,
}


class BeliefUpdate(_Model):
    """The hybrid's case-2 update B(att) ← (B(att) + β) / 2: ``attribute: before → after``."""

    attribute: str
    before: float
    after: float


class BeliefChange(_Model):
    """How a step changed a factored belief: an update before acting, then the filtered attribute."""

    update: BeliefUpdate | None = None
    filtered: str | None = None  # the attribute acted on, which leaves B after the step
    # selection hcm over k answers: the other answers' updates, applied before ``update``
    more_updates: list[BeliefUpdate] = Field(default_factory=list)


class NoLog(_Model):
    """Planners that log nothing (``oracle``, ``random``)."""

    type: Literal["none"] = "none"


class GreedyLog(BeliefChange):
    """``greedy``: B of the attribute acted on."""

    type: Literal["greedy"] = "greedy"
    belief: float


class POMCPLog(_Model):
    """``pomcp`` / ``pomcp+hcm``: the chosen action's value and visits, the particles and tree nodes;
    ``random`` when the particles ran out and the action is uniform over the untried ones."""

    type: Literal["pomcp"] = "pomcp"
    value: float | None = None
    visits: int | None = None
    particles: int
    nodes: int | None = None
    random: bool = False


class LLMLog(_Model):
    """``llm``: the LLM call, and the action executed (the LLM's, as is)."""

    type: Literal["llm"] = "llm"
    llm: LLMCall
    final_action: str
    # options samples: k > 1 — every answer of the step (``llm`` is the one selected), the rule
    samples: list[LLMCall] = Field(default_factory=list)
    selection: str | None = None
    distribution: dict[str, float] = Field(default_factory=dict)  # policy score: p_LLM of every untried action


class HybridLog(BeliefChange):
    """``llm+hcm`` (paper §3.3): the LLM call, the case (1 not in B, 2 not in the HCM → updated,
    3 in the HCM → executed) and the action executed."""

    type: Literal["hybrid"] = "hybrid"
    llm: LLMCall
    case: int = Field(ge=1, le=3)
    final_action: str
    samples: list[LLMCall] = Field(default_factory=list)  # as LLMLog.samples
    selection: str | None = None
    distribution: dict[str, float] = Field(default_factory=dict)  # as LLMLog.distribution

    @model_validator(mode="before")
    @classmethod
    def _derive_override(cls, data: Any) -> Any:
        """A record stored before ``LLMCall.failure``: a valid new answer that case 2 replaced by
        another action is ``ok-but-overridden`` (FailureClass)."""
        llm = data.get("llm") if isinstance(data, dict) else None
        if isinstance(llm, dict) and llm.get("failure") is None and data.get("case") == 2 and llm.get("status") == "ok":
            if llm.get("parsed_action") != data.get("final_action"):
                data = {**data, "llm": {**llm, "failure": FailureClass.OK_BUT_OVERRIDDEN}}
        return data

    @property
    def updated(self) -> str | None:
        """The attribute the case-2 update raised, if any."""
        return self.update.attribute if self.update is not None else None


class ExtraLog(_Model):
    """A planner's own mapping (third-party planners that return a dict as ``Decision.info``)."""

    type: Literal["extra"] = "extra"
    values: dict[str, Any] = Field(default_factory=dict)


DecisionLog = Annotated[NoLog | GreedyLog | POMCPLog | LLMLog | HybridLog | ExtraLog, Field(discriminator="type")]


def llm_calls(log: DecisionLog) -> list[LLMCall]:
    """The LLM calls of one step's log (none for planners without an LLM): every sample when
    the step drew several (``samples``), else the one call."""
    samples = getattr(log, "samples", None)
    if samples:
        return list(samples)
    call = getattr(log, "llm", None)
    return [call] if isinstance(call, LLMCall) else []


def row_usage(row: Mapping[str, Any]) -> tuple[Spend, Spend]:
    """(paid, served by the cache) of an episode's LLM calls, from its row or JSON form (its ``trajectory`` or
    ``steps`` list, as dicts): calls, tokens and USD. A call that was a cache hit (or waited for an identical
    request in flight) paid nothing."""
    steps = row.get("trajectory", row.get("steps"))
    paid, cached = Spend(), Spend()
    for step in steps if isinstance(steps, list) else ():
        info = step.get("info") if isinstance(step, dict) else None
        if not isinstance(info, dict):
            continue
        calls = info.get("samples") or ([info["llm"]] if isinstance(info.get("llm"), dict) else [])
        for c in calls:
            if not isinstance(c, dict):
                continue
            one = Spend(1, int(c.get("prompt_tokens") or 0), int(c.get("cached_prompt_tokens") or 0),
                        int(c.get("completion_tokens") or 0), int(c.get("reasoning_tokens") or 0),
                        float(c.get("cost_usd") or 0.0), int(c.get("cost_usd") is None and not c.get("cache_hit")),
                        int(bool(c.get("usage_estimated"))))
            if c.get("cache_hit"):
                cached = cached + one
            else:
                paid = paid + one
    return paid, cached


def step_failure(step: Step) -> FailureClass | None:
    """The failure class of the answer a step acted on (None for planners without an LLM)."""
    call = getattr(step.info, "llm", None)
    return call.failure if isinstance(call, LLMCall) else None


# ----- steps and episodes ---------------------------------------------------------------
class Step(_Model):
    """One executed step and the planner's decision log."""

    step: int
    action: str
    attribute: str | None
    kind: StepKind
    observation: bool
    reward: int
    basu_reward: int
    info: DecisionLog = Field(default_factory=NoLog)


class CausalModelRef(_Model):
    """Which causal model (HCM) the episode used: its name and where it came from."""

    name: str
    source: str = ""
    digest: str = ""  # CausalModel.digest(): names the attribute set (empty in records written before it)


#: Totals filled in from the steps when not given (and checked against them when both are).
_TOTALS = ("n_steps", "reward", "basu_reward", "prompt_tokens", "completion_tokens", "llm_s")


def _totals(steps: Sequence[Step]) -> dict[str, Any]:
    calls = [c for s in steps for c in llm_calls(s.info)]
    return {
        "n_steps": len(steps),
        "reward": sum(s.reward for s in steps),
        "basu_reward": sum(s.basu_reward for s in steps),
        "prompt_tokens": sum(c.prompt_tokens for c in calls),
        "completion_tokens": sum(c.completion_tokens for c in calls),
        "llm_s": sum(c.latency_s for c in calls),
    }


#: Record fields whose store column has another name (the store's schema since its first version):
#: the documented aliases of the store row, and only there (the JSON form uses the field names).
ROW_ALIASES = {"n_steps": "steps", "steps": "trajectory"}


class EpisodeRecord(_Model):
    """One played episode, as returned by ``run_episode``, stored, printed and reported.

    ``steps`` may be empty for a record read without its trajectory (``n_steps`` and the
    totals still hold); otherwise the totals are the sums over the steps.
    """

    # what was played
    object: str
    task: str
    fault: str | None = None
    causal_model: CausalModelRef | None = None
    planner: str
    planner_settings: dict[str, Any] = Field(default_factory=dict)
    seed: int | None = None
    kind: Literal["simulated", "assist"] = "simulated"  # assist: played with a person (causalplan assist / serve)
    # what happened
    steps: list[Step] = Field(default_factory=list)
    initial_belief: dict[str, float] | None = None  # B_0 of a factored-belief planner, else None
    terminal: bool
    max_reward: int
    basu_max_reward: int
    n_steps: int
    reward: int
    basu_reward: int
    prompt_tokens: int = 0
    completion_tokens: int = 0
    llm_s: float = 0.0
    elapsed_s: float = 0.0
    planner_s: float = 0.0
    # grid episodes: the identity in the experiment, and what produced the record
    experiment_id: str | None = None
    config_hash: str | None = None
    episode_key: str | None = None
    planner_label: str | None = None
    run_index: int | None = None
    provenance: dict[str, Any] | None = None
    created_at: str | None = None

    @model_validator(mode="before")
    @classmethod
    def _fill_totals(cls, data: Any) -> Any:
        if not isinstance(data, dict):
            return data
        steps = [s if isinstance(s, Step) else Step.model_validate(s) for s in data.get("steps") or ()]
        totals = _totals(steps)
        for name in _TOTALS:
            given = data.get(name)
            if given is None or not steps:  # a record read without its trajectory keeps its totals
                continue
            ok = abs(float(given) - totals[name]) < 1e-6 if name == "llm_s" else given == totals[name]
            if not ok:
                raise ValueError(f"{name} = {given} disagrees with the steps ({totals[name]})")
        return {**totals, **{k: v for k, v in data.items() if v is not None}, "steps": steps}

    # ----- derived --------------------------------------------------------------------
    @property
    def reward_pct(self) -> float:
        """The paper's reward as % of the maximum: (P + n) - (s - 1) if solved in s steps, else -s."""
        return percent(self.reward, self.max_reward)

    @property
    def basu_reward_pct(self) -> float:
        return percent(self.basu_reward, self.basu_max_reward)

    @property
    def actions(self) -> list[str]:
        return [s.action for s in self.steps]

    def beliefs(self) -> list[StepBelief] | None:
        """B before and after each step's update (None for planners without a factored belief)."""
        return replay_beliefs(self.initial_belief, self.steps)

    # ----- the JSON / store-row form ----------------------------------------------------
    def to_dict(self) -> dict[str, Any]:
        """The JSON form: every field under its Python name (``n_steps`` the count, ``steps`` the
        list of steps) plus ``reward_pct`` and ``basu_reward_pct``."""
        data = self.model_dump(mode="json")
        data["reward_pct"] = self.reward_pct
        data["basu_reward_pct"] = self.basu_reward_pct
        return data

    def to_json(self) -> str:
        """:meth:`to_dict` as one line of JSON (``causalplan run --json``)."""
        return json.dumps(self.to_dict(), sort_keys=True)

    def to_row(self) -> dict[str, Any]:
        """The JSON-ready store row: :meth:`to_dict` with the two store columns of :data:`ROW_ALIASES`
        (``steps`` is the count, ``trajectory`` the steps)."""
        return {ROW_ALIASES.get(k, k): v for k, v in self.to_dict().items()}

    @classmethod
    def from_row(cls, row: Mapping[str, Any]) -> EpisodeRecord:
        """A stored row (JSON columns decoded) or the JSON form (:meth:`to_dict`) as a record; keys
        the record does not hold (``id``, the percents) are dropped. The store row is told by its
        columns (``trajectory``, or ``steps`` a count). A row read without its trajectory gives ``steps == []``."""
        stored = "trajectory" in row or ("n_steps" not in row and not isinstance(row.get("steps", []), list))
        back = {v: k for k, v in ROW_ALIASES.items()} if stored else {}
        fields = cls.model_fields
        data = {back.get(k, k): v for k, v in row.items() if back.get(k, k) in fields}
        return cls.model_validate(data)


# ----- belief replay --------------------------------------------------------------------
class StepBelief(NamedTuple):
    """B when a step was decided, and B after its update (before the filter) — Fig. 8's belief."""

    before: dict[str, float]
    after: dict[str, float]


class BeliefReplay:
    """Rebuilds a factored belief step by step from the prior and each step's :class:`BeliefChange`."""

    def __init__(self, initial: Mapping[str, float]):
        self.belief: dict[str, float] = dict(initial)

    def advance(self, step: Step) -> StepBelief:
        before = dict(self.belief)
        log = step.info
        if isinstance(log, BeliefChange):
            for more in log.more_updates:
                self.belief[more.attribute] = more.after
            if log.update is not None:
                self.belief[log.update.attribute] = log.update.after
            after = dict(self.belief)
            if log.filtered is not None:
                self.belief.pop(log.filtered, None)
        else:
            after = dict(self.belief)
        return StepBelief(before, after)


def replay_beliefs(initial: Mapping[str, float] | None, steps: Sequence[Step]) -> list[StepBelief] | None:
    """B before and after the update of every step, replayed from B_0; None without a prior."""
    if initial is None:
        return None
    replay = BeliefReplay(initial)
    return [replay.advance(s) for s in steps]


def iter_beliefs(record: EpisodeRecord) -> Iterator[tuple[Step, StepBelief | None]]:
    """Each step with its replayed belief (None for planners without a factored belief)."""
    beliefs = record.beliefs()
    for i, step in enumerate(record.steps):
        yield step, (beliefs[i] if beliefs is not None else None)
