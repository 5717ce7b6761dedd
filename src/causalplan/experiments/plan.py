"""What a grid will ask its LLMs and what that may cost, worked out before anything runs and without sending a
request (``causalplan experiment plan``; a run stores the plan it starts from, :meth:`Store.add_plan`, so the
report shows the estimate beside what was spent).

For every LLM planner of the grid (each label is one group; its backend and model come from building the planner
as a run builds it, with :func:`~causalplan.llm.backends.base.planning_only`: no key needed, nothing sent), over
the episodes not yet stored:

- **calls**: the worst case is the step limit (A actions) × the samples per step (option ``samples``); the
  expected figure sums P(the episode reaches step s) over its steps, from the distribution of the episode's
  length — *measured* from the stored episodes of the same planner, object and task when there are any, else a
  *closed form* (:func:`~causalplan.planners.closed_form.steps_distribution`): ``llm`` as random play without
  repeats, ``llm+hcm`` as greedy on the HCM (α, its tie-break) — what each plays with an LLM that adds nothing.
  A capable LLM needs fewer steps; one that repeats itself (the embedded 135M model) needs more, up to the limit.
- **prompt tokens**: the real prompts (:func:`~causalplan.llm.prompts.build_messages`) with a history of growing
  length (the object's actions, the HCM's first for ``llm+hcm``, each observed a failure), counted with the
  model's own tokenizer where one is known (:func:`~causalplan.llm.tokens.counter_of`), else the estimate,
  labelled as one; the ``samples`` of one step share one prompt (one ``n = k`` request).
- **completion tokens**: measured (the mean a call of the stored episodes) or assumed
  (:data:`ASSUMED_ANSWER_TOKENS`, by the prompt's reasoning mode), at most the answer limit a call; a reasoning
  model's hidden reasoning is part of them: its allowance is the answer limit
  (:data:`~causalplan.llm.backends.base.DEFAULT_REASONING_MAX_TOKENS` a call by default), the expected figure
  measured or assumed (:data:`ASSUMED_REASONING_TOKENS`, by reasoning effort).
- **the response cache**: each episode is replayed with the planner's own backend stack swapped for a
  cache-reading stub (the stack's :class:`~causalplan.llm.cache.CachedBackend` key and file; the real planner,
  so the same requests in the same order) up to its first miss: those requests are answered, exactly, and free;
  an episode replayed to its end costs nothing. The rest of an episode that stopped at step j is expected as
  the distribution above given that it passed step j.
- **cost** in USD per model and in total from the price table (:mod:`causalplan.llm.pricing`: shipped and dated,
  or the user's), for what is paid (expected and worst); the provider's prompt cache (cached input tokens, billed
  lower) is counted where stored episodes measured it, else taken as none (an upper figure).
"""

from __future__ import annotations

import json
import time
from collections import defaultdict
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field, fields, replace
from pathlib import Path
from typing import Any

from causalplan.errors import CausalplanError, ConfigError, one_line
from causalplan.experiments.config import Experiment
from causalplan.experiments.episode import episode_problem
from causalplan.experiments.grid import EpisodeSpec, expand
from causalplan.experiments.store import Store
from causalplan.llm.backends.base import LLMBackend, LLMRequest, LLMResponse, planning_only
from causalplan.llm.backends.registry import match_spec
from causalplan.llm.cache import CachedBackend
from causalplan.llm.meter import Spend
from causalplan.llm.pricing import FREE_BACKENDS, Price, PriceTable, no_price_hint
from causalplan.llm.prompts import HistoryEntry, build_messages
from causalplan.llm.tokens import ESTIMATE, TokenCounter, counter_of
from causalplan.llm.wrappers import Wrapper
from causalplan.objects import CausalModel, Task
from causalplan.planners.closed_form import steps_distribution
from causalplan.planners.registry import make_planner, planner_info
from causalplan.planners.run import run_episode
from causalplan.pomdp.problem import Problem
from causalplan.redact import redact_url

#: Visible answer tokens a call is assumed to take when no stored episode measured them, by the prompt's reasoning
#: mode (planner option ``reasoning``): the paper's answer explains itself in a sentence or three before the JSON
#: action; ``short`` asks for at most 40 characters of reason, ``none`` for the action alone. Constrained answers
#: (a JSON schema, ``reasoning_max_chars``) are shorter: the embedded SmolLM2 wrote ~125 tokens free and ~55
#: constrained on the paper's prompt here.
ASSUMED_ANSWER_TOKENS = {"full": 100, "short": 40, "none": 25}
ASSUMED_CONSTRAINED_ANSWER_TOKENS = {"full": 55, "short": 35, "none": 20}
#: Hidden reasoning tokens a call of a reasoning model is assumed to spend when none were measured, by its
#: reasoning effort (none given: the provider's default, medium). A guess for a one-step choice like this one, not
#: a measurement: play a few episodes (``experiment run … --limit N``) and plan again for a measured figure.
ASSUMED_REASONING_TOKENS = {"low": 500, "medium": 1_500, "high": 4_000}
DEFAULT_EFFORT = "medium"
#: Priced names of reasoning models the backend does not treat as such (they take a temperature, and their
#: reasoning is billed as completion tokens all the same).
REASONING_PRICED_AS = frozenset({"deepseek-r1"})

_CLOSED_FORM = {
    "llm": "closed form: random play without repeats (what llm plays with an LLM that adds nothing)",
    "llm+hcm": "closed form: greedy on the HCM (what llm+hcm plays with an LLM that adds nothing)",
}


# ----- the figures -------------------------------------------------------------------------------
@dataclass
class Figures:
    """What a set of episodes asks of its LLM: requests (``calls``) and tokens answered by the response cache
    (``_cached``, exact) and paid for (``_paid_expected``, ``_paid_worst``); ``episodes_cached``: episodes the
    cache answers to their end. ``reasoning_tokens`` are part of the completion tokens."""

    episodes: int = 0
    episodes_cached: int = 0
    calls_cached: int = 0
    calls_paid_expected: float = 0.0
    calls_paid_worst: int = 0
    prompt_tokens_cached: int = 0
    prompt_tokens_paid_expected: float = 0.0
    prompt_tokens_paid_worst: int = 0
    completion_tokens_cached: int = 0
    completion_tokens_paid_expected: float = 0.0
    completion_tokens_paid_worst: int = 0
    reasoning_tokens_paid_expected: float = 0.0
    reasoning_tokens_paid_worst: int = 0

    def add(self, other: Figures) -> None:
        for f in fields(self):
            setattr(self, f.name, getattr(self, f.name) + getattr(other, f.name))

    @property
    def calls_expected(self) -> float:
        return self.calls_cached + self.calls_paid_expected

    @property
    def calls_worst(self) -> int:
        return self.calls_cached + self.calls_paid_worst

    def to_json(self) -> dict[str, Any]:
        out: dict[str, Any] = {f.name: round(getattr(self, f.name)) for f in fields(self)}
        out["calls_expected"] = round(self.calls_expected)
        out["calls_worst"] = self.calls_worst
        for kind in ("prompt_tokens", "completion_tokens"):
            out[f"{kind}_expected"] = round(getattr(self, f"{kind}_cached") + getattr(self, f"{kind}_paid_expected"))
            out[f"{kind}_worst"] = getattr(self, f"{kind}_cached") + getattr(self, f"{kind}_paid_worst")
        return dict(sorted(out.items()))


@dataclass
class Cost:
    """USD of the paid requests: ``expected`` and ``worst`` (None: no price known for a model they include)."""

    expected: float | None = 0.0
    worst: float | None = 0.0
    unpriced: list[str] = field(default_factory=list)  # the models without a price

    def add(self, other: Cost) -> None:
        self.expected = None if self.expected is None or other.expected is None else self.expected + other.expected
        self.worst = None if self.worst is None or other.worst is None else self.worst + other.worst
        self.unpriced += [m for m in other.unpriced if m not in self.unpriced]

    def to_json(self) -> dict[str, Any]:
        return {"cost_usd_expected": _usd(self.expected), "cost_usd_worst": _usd(self.worst),
                "unpriced_models": list(self.unpriced)}


def _usd(value: float | None) -> float | None:
    return None if value is None else round(value, 4)


@dataclass
class PlannerPlan:
    """One LLM planner (label) of the grid: its model, what it will ask, how each figure was found, what it costs."""

    planner: str  # the label
    name: str  # the registered planner
    backend: str
    model: str
    figures: Figures
    calls_how: str
    tokens_how: str
    tokens_exact: bool
    completion_how: str
    samples: int = 1
    answer_limit_tokens: int = 0  # the answer token limit a call (a reasoning model's reasoning included)
    reasoning_model: bool = False
    reasoning_effort: str | None = None
    reasoning_how: str = ""
    cache_how: str = ""
    price: Price | None = None
    price_source: str = ""
    cost: Cost = field(default_factory=Cost)
    notes: list[str] = field(default_factory=list)

    def to_json(self) -> dict[str, Any]:
        price = None if self.price is None else {"usd_per_1m_input": self.price.input, "usd_per_1m_output": self.price.output,
                                                 "usd_per_1m_cached_input": self.price.cached_input}
        return {
            "planner": self.planner, "name": self.name, "backend": self.backend, "model": self.model,
            "samples_per_step": self.samples, "answer_limit_tokens_per_call": self.answer_limit_tokens,
            **self.figures.to_json(),
            "calls_how": self.calls_how, "tokens_how": self.tokens_how, "tokens_exact": self.tokens_exact,
            "completion_how": self.completion_how, "cache_how": self.cache_how,
            "reasoning_model": self.reasoning_model, "reasoning_effort": self.reasoning_effort,
            "reasoning_allowance_tokens_per_call": self.answer_limit_tokens if self.reasoning_model else 0,
            "reasoning_how": self.reasoning_how,
            "price": price, "price_source": self.price_source, **self.cost.to_json(), "notes": list(self.notes),
        }


@dataclass
class ModelPlan:
    """The planners of one (backend, model), added up."""

    backend: str
    model: str
    planners: list[str]
    figures: Figures
    cost: Cost
    price_source: str

    def to_json(self) -> dict[str, Any]:
        return {"backend": self.backend, "model": self.model, "planners": list(self.planners), **self.figures.to_json(),
                **self.cost.to_json(), "price_source": self.price_source}


@dataclass
class Plan:
    """What ``experiment plan`` prints (:meth:`text`, :meth:`to_json`) and a run stores."""

    experiment: str
    config_hash: str
    store: str | None
    episodes_total: int
    episodes_llm: int
    episodes_stored: int
    episodes_llm_stored: int
    planners: list[PlannerPlan]
    models: list[ModelPlan]
    total: Figures
    cost: Cost
    prices_date: str
    prices_given: list[str]
    spent_before: Spend | None = None  # what the store says the experiment paid before this plan
    notes: list[str] = field(default_factory=list)
    plan_s: float = 0.0

    def to_json(self) -> dict[str, Any]:
        return {
            "experiment": self.experiment, "config_hash": self.config_hash, "store": self.store,
            "requests_sent": 0,
            "episodes_total": self.episodes_total, "episodes_with_llm": self.episodes_llm,
            "episodes_stored": self.episodes_stored, "episodes_with_llm_stored": self.episodes_llm_stored,
            "episodes_to_play": self.episodes_total - self.episodes_stored,
            "episodes_with_llm_to_play": self.episodes_llm - self.episodes_llm_stored,
            "prices_date": self.prices_date, "prices_given": list(self.prices_given),
            "planners": [p.to_json() for p in self.planners],
            "models": [m.to_json() for m in self.models],
            "total": {**self.total.to_json(), **self.cost.to_json()},
            "spent_before": None if self.spent_before is None else self.spent_before.to_json(),
            "notes": list(self.notes), "plan_s": round(self.plan_s, 3),
        }

    def text(self) -> str:
        return _text(self)


# ----- planning ----------------------------------------------------------------------------------
def plan_experiment(exp: Experiment, store: Store | str | Path | None = None, prices: PriceTable | None = None) -> Plan:
    """The :class:`Plan` of ``exp`` (see the module docstring); ``store``: the results store whose episodes are
    already played (a path that does not exist is no store: nothing stored). Sends no request and writes nothing
    to the store."""
    started = time.perf_counter()
    prices = prices if prices is not None else PriceTable()
    notes: list[str] = []
    st = _open(store)
    exp, elicit_notes = _without_elicitation(exp, st)
    notes += elicit_notes
    specs = expand(exp)
    llm_labels = {p.label for p in exp.planners if _asks_llm(p.name)}
    finished: set[str] = set()
    spent: Spend | None = None
    if st is not None:
        stored = st.experiment(exp.name)
        if stored is not None and stored.config_hash not in (exp.config_hash, exp.legacy_config_hash):
            notes.append(f"the store holds {exp.name} with another config hash ({stored.config_hash}): "
                         "`experiment run` refuses it there (another --store or --name); counted as nothing stored")
        elif stored is not None:
            finished = st.finished_keys(exp.name)
            spent = st.spend(exp.name)
    llm_specs = [s for s in specs if s.planner_label in llm_labels]
    measured = _Measured.read(st, exp.name, [s.key for s in llm_specs if s.key in finished]) if finished else _Measured()
    todo: dict[str, list[EpisodeSpec]] = defaultdict(list)
    for s in llm_specs:
        if s.key not in finished:
            todo[s.planner_label].append(s)
    planners = [_plan_planner(p, todo.get(p.label, []), measured, prices) for p in exp.planners if p.label in llm_labels]
    models = _by_model(planners, prices)
    total, cost = Figures(), Cost()
    for m in models:
        total.add(m.figures)
        cost.add(m.cost)
    return Plan(
        experiment=exp.name, config_hash=exp.config_hash, store=None if st is None else redact_url(st.url),
        episodes_total=len(specs), episodes_llm=len(llm_specs),
        episodes_stored=sum(s.key in finished for s in specs), episodes_llm_stored=sum(s.key in finished for s in llm_specs),
        planners=planners, models=models, total=total, cost=cost, prices_date=prices.date,
        prices_given=sorted(prices.overridden), spent_before=spent, notes=notes, plan_s=time.perf_counter() - started,
    )


def _open(store: Store | str | Path | None) -> Store | None:
    if store is None or isinstance(store, Store):
        return store
    text = str(store)
    if "://" not in text and not Path(text).is_file():
        if Path(text).exists():
            raise ConfigError(f"--store {text}: not a results store (a folder or another kind of file)")
        return None  # no store yet: nothing stored (and none is made)
    return Store(text)


def _asks_llm(name: str) -> bool:
    try:
        return bool(planner_info(name).llm)
    except CausalplanError:
        return False


def _without_elicitation(exp: Experiment, st: Store | None) -> tuple[Experiment, list[str]]:
    """``exp`` with every ``llm:SPEC`` causal model not yet elicited replaced, for planning, by the stored one or a
    stand-in with the expert model's attributes (planning must not elicit: that asks an LLM). The experiment given is
    not changed."""
    from causalplan.experiments.elicitations import llm_spec_of, model_from_row
    from causalplan.objects import load_object

    if not any(llm_spec_of(m) is not None and isinstance(m, str) for ms in exp.causal_models.values() for m in ms):
        return exp, []
    notes: list[str] = []
    models: dict[tuple[str, str], list[Any]] = {}
    for (name, task), entries in exp.causal_models.items():
        out = []
        for entry in entries:
            spec = llm_spec_of(entry) if isinstance(entry, str) else None
            if spec is None:
                out.append(entry)
                continue
            obj = load_object(next(o.ref for o in exp.objects if o.name == name))
            row = st.elicitation(exp.name, name, task, spec, exp.config.seed) if st is not None else None
            if row is not None:
                out.append(model_from_row(obj, row))
                continue
            expert = obj.causal_model(Task(task))
            out.append(CausalModel(name=f"llm:{spec}", task=expert.task, attributes=expert.attributes,
                                   source="stand-in for planning"))
            notes.append(f"the causal model llm:{spec} of {name} {task} is not elicited yet: its elicitation request is "
                         "not counted, and the expert model stands in for it")
        models[(name, task)] = out
    return replace(exp, causal_models=models), notes


# ----- measured from stored episodes -------------------------------------------------------------
@dataclass
class _CallStats:
    calls: int = 0
    completion: int = 0
    reasoning: int = 0
    reasoning_reported: int = 0
    paid_prompt: int = 0
    paid_cached_prompt: int = 0

    def completion_per_call(self) -> float | None:
        return self.completion / self.calls if self.calls else None

    def reasoning_per_call(self) -> float | None:
        return self.reasoning / self.reasoning_reported if self.reasoning_reported else None

    def cached_fraction(self) -> float | None:
        return self.paid_cached_prompt / self.paid_prompt if self.paid_prompt else None


@dataclass
class _Measured:
    """What the stored episodes of the experiment's LLM planners measured: episode lengths per (label, object,
    task), and per label the completion and reasoning tokens a call and the share of the paid prompt tokens the
    provider's prompt cache served."""

    lengths: dict[tuple[str, str, str], list[int]] = field(default_factory=dict)
    calls: dict[str, _CallStats] = field(default_factory=dict)

    @classmethod
    def read(cls, st: Store | None, experiment: str, keys: list[str]) -> _Measured:
        out = cls()
        if st is None or not keys:
            return out
        for row in st.episodes(experiment, keys=keys):
            label = str(row["planner_label"])
            out.lengths.setdefault((label, str(row["object"]), str(row["task"])), []).append(int(row["steps"]))
            stats = out.calls.setdefault(label, _CallStats())
            for step in row.get("trajectory") or []:
                for call in _step_calls(step.get("info") or {}):
                    stats.calls += 1
                    stats.completion += int(call.get("completion_tokens") or 0)
                    if call.get("reasoning_tokens") is not None:
                        stats.reasoning += int(call["reasoning_tokens"])
                        stats.reasoning_reported += 1
                    if not call.get("cache_hit"):
                        stats.paid_prompt += int(call.get("prompt_tokens") or 0)
                        stats.paid_cached_prompt += int(call.get("cached_prompt_tokens") or 0)
        return out


def _step_calls(info: dict[str, Any]) -> list[dict[str, Any]]:
    """The LLM calls of a stored step's decision log (as :func:`~causalplan.planners.record.llm_calls`, on the
    stored JSON: reading the records typed would cost a second on the paper's grid)."""
    samples = info.get("samples")
    if samples:
        return list(samples)
    call = info.get("llm")
    return [call] if isinstance(call, dict) else []


# ----- one planner ---------------------------------------------------------------------------------
class _Miss(Exception):
    """The replay reached a request the response cache does not hold."""


@dataclass
class _Tally:
    steps: int = 0
    hits: int = 0
    step_hits: int = 0  # hits in the step under way
    prompt: int = 0
    completion: int = 0
    reasoning: int = 0

    def hit(self, r: LLMResponse) -> None:
        self.hits += 1
        self.step_hits += 1
        self.prompt += r.prompt_tokens
        self.completion += r.completion_tokens
        self.reasoning += int(r.reasoning_tokens or 0)


class _CacheOnly(Wrapper):
    """A planner's backend stack answered from its response cache only (the :class:`CachedBackend` of the stack:
    its key, its file); a request it does not hold ends the replay. Never sends anything."""

    def __init__(self, cached: CachedBackend):
        super().__init__(cached.inner)
        self.cached = cached
        self.tally = _Tally()

    def generate(self, request: LLMRequest) -> LLMResponse:
        return self.generate_many([request])[0]

    def generate_many(self, requests: list[LLMRequest]) -> list[LLMResponse]:
        stored = [self.cached.cache.get(self.cached.key(r)) for r in requests]
        for r in stored:
            if r is not None:
                self.tally.hit(r)
        if any(r is None for r in stored):
            raise _Miss
        self.tally.step_hits = 0
        return [r.model_copy(update={"cache_hit": True, "latency_s": 0.0}) for r in stored if r is not None]


def _cached_backend(backend: Any) -> CachedBackend | None:
    """The response-cache layer of a backend stack (wherever it sits), or None (the cache is off)."""
    while backend is not None:
        if isinstance(backend, CachedBackend):
            return backend
        backend = getattr(backend, "inner", None)
    return None


def _raw_backend(backend: Any) -> Any:
    while hasattr(backend, "inner"):
        backend = backend.inner
    return backend


@dataclass
class _Replay:
    steps: int = 0  # whole steps answered
    extra_hits: int = 0  # samples of the next step answered (the step's other samples were not)
    hits: int = 0
    prompt: int = 0
    completion: int = 0
    reasoning: int = 0
    complete: bool = False  # the episode ended within what the cache answers


def _replay(planner: Any, stub: _CacheOnly, spec: EpisodeSpec, problem: Problem) -> _Replay:
    stub.tally = tally = _Tally()

    def stepped(_: Any) -> None:
        tally.steps += 1
        tally.step_hits = 0

    complete = False
    try:
        run_episode(problem, planner, spec.seed, on_step=stepped)
        complete = True
    except _Miss:
        pass
    except CausalplanError:  # a stored answer the planner refuses (e.g. no logprobs for beta: logprobs): the run
        pass  # would stop there too; what was answered before it counts
    return _Replay(tally.steps, tally.step_hits, tally.hits, tally.prompt, tally.completion, tally.reasoning, complete)


def _plan_planner(p: Any, todo: list[EpisodeSpec], measured: _Measured, prices: PriceTable) -> PlannerPlan:
    """The :class:`PlannerPlan` of one LLM planner (``p``: a :class:`~causalplan.experiments.config.ResolvedPlanner`)."""
    notes: list[str] = []
    planner: Any = None
    try:
        with planning_only():
            planner = make_planner(p.name, **p.options)
    except CausalplanError as exc:
        notes.append(f"the planner cannot be built here ({one_line(exc)}): no cache replay, prompt tokens estimated")
    backend_stack: LLMBackend | None = getattr(planner, "backend", None)
    if backend_stack is not None:
        backend, model = backend_stack.name, backend_stack.model
    else:
        llm = str(p.options.get("llm") or "")
        info, found = match_spec(llm) if llm else (None, {})
        backend, model = (info.name if info else "?"), str(found.get("model") or found.get("model_path") or llm)
    raw = _raw_backend(backend_stack) if backend_stack is not None else None
    price = None if backend in FREE_BACKENDS else prices.lookup(model)
    priced_as = prices.priced_as(model)
    effort = getattr(raw, "reasoning_effort", None)
    reasoning = bool(getattr(raw, "reasoning", False)) or priced_as in REASONING_PRICED_AS
    samples = int(getattr(planner, "samples", p.options.get("samples", 1)) or 1)
    mode = str(getattr(planner, "reasoning", p.options.get("reasoning", "full")))
    mask = str(getattr(planner, "mask", p.options.get("mask", "none")))
    limit = int(getattr(planner, "answer_max_tokens", 0) or p.options.get("max_tokens") or 0)
    counter: TokenCounter = ESTIMATE
    if backend_stack is not None:
        try:
            counter = counter_of(backend_stack)
        except CausalplanError as exc:
            notes.append(f"the model's tokenizer cannot be read ({one_line(exc)}): prompt tokens estimated")

    stats = measured.calls.get(p.label) or _CallStats()
    constrained = bool(getattr(planner, "constrained", False))
    assumed = ASSUMED_CONSTRAINED_ANSWER_TOKENS if constrained else ASSUMED_ANSWER_TOKENS
    answer = float(assumed.get(mode, assumed["full"]))
    answers = f"the {mode!r} reasoning prompt{', constrained' if constrained else ''}"
    per_reasoning = float(ASSUMED_REASONING_TOKENS.get(str(effort or DEFAULT_EFFORT), ASSUMED_REASONING_TOKENS[DEFAULT_EFFORT]))
    measured_completion, measured_reasoning = stats.completion_per_call(), stats.reasoning_per_call()
    if measured_completion is not None:
        per_completion = measured_completion
        completion_how = f"measured: {per_completion:,.0f} a call over {stats.calls:,} stored calls"
    elif reasoning:
        per_completion = answer + per_reasoning
        completion_how = f"assumed: {answer:.0f} answer tokens a call ({answers}) + the expected reasoning"
    else:
        per_completion = answer
        completion_how = f"assumed: {answer:.0f} a call ({answers})"
    if limit:
        per_completion = min(per_completion, float(limit))
    if not reasoning:
        per_reasoning, reasoning_how = 0.0, "not a reasoning model"
    elif measured_reasoning is not None:
        per_reasoning = min(measured_reasoning, per_completion)
        reasoning_how = f"measured: {measured_reasoning:,.0f} a call over {stats.reasoning_reported:,} stored calls"
    else:
        per_reasoning = min(per_reasoning, per_completion)
        reasoning_how = (f"assumed: {per_reasoning:,.0f} a call at reasoning effort {effort or DEFAULT_EFFORT} (a guess; "
                         "play a few episodes with --limit and plan again to measure it)")
    cached_fraction = stats.cached_fraction()

    cached = _cached_backend(backend_stack) if planner is not None else None
    stub: _CacheOnly | None = None
    if planner is None:
        cache_how = "not replayed (the planner could not be built)"
    elif cached is None:
        cache_how = "the response cache is off for this planner: nothing is answered from it"
    elif getattr(planner, "evolve", False):
        cache_how = "not replayed (an evolving causal model is learnt while the chain plays): none counted as cached"
    else:
        stub = _CacheOnly(cached)
        planner.backend = stub
        if getattr(planner, "scorer", None) is not None:  # policy score asks the backend itself, uncached
            planner.scorer = _no_scores
        cache_how = f"replayed from {cached.cache.path} up to each episode's first miss (exact)"

    figures = Figures()
    prompts: dict[tuple[str, str, str], list[int]] = {}
    tails: dict[tuple[str, str, str, str | None], list[float]] = {}
    how_cells: dict[str, int] = defaultdict(int)
    for spec in todo:
        problem = episode_problem(spec.object_ref, spec.task, spec.fault, spec.hcm if spec.hcm is not None else spec.causal_model)
        cell = (spec.object, spec.task, spec.causal_model)
        if cell not in prompts:
            prompts[cell] = _prompt_tokens(problem, p.name, mode, mask, backend, counter)
        episode_cell = (*cell, spec.fault)
        if episode_cell not in tails:
            lengths = measured.lengths.get((p.label, spec.object, spec.task))
            if lengths:
                dist = _empirical(lengths, problem.n_actions)
                how = (f"measured from {len(lengths)} stored episode{'s' if len(lengths) != 1 else ''} of this planner, "
                       "object and task")
            else:
                dist, how = _closed_form(problem, p.name, planner, p.options), _CLOSED_FORM.get(p.name, _CLOSED_FORM["llm"])
            how_cells[how] += 1
            tails[episode_cell] = _tails(dist)
        replayed = _replay(planner, stub, spec, problem) if stub is not None else _Replay()
        figures.add(_episode_figures(tails[episode_cell], prompts[cell], samples, replayed, per_completion, per_reasoning,
                                     limit, reasoning))

    cost = Cost()
    if backend not in FREE_BACKENDS and price is None:
        cost = Cost(None, None, [model])
        notes.append(no_price_hint(model))
    elif price is not None:
        provider_cached = (cached_fraction or 0.0) * figures.prompt_tokens_paid_expected
        cost = Cost(price.cost(round(figures.prompt_tokens_paid_expected), round(figures.completion_tokens_paid_expected),
                               round(provider_cached)),
                    price.cost(figures.prompt_tokens_paid_worst, figures.completion_tokens_paid_worst, 0))
    discount = price is not None and price.cached_input is not None and price.cached_input < price.input
    if discount and cached_fraction is None:
        notes.append("no provider prompt cache counted (cached input tokens bill lower: the expected cost is an upper figure)")
    elif discount and cached_fraction is not None:
        notes.append(f"the provider's prompt cache served {100 * cached_fraction:.0f} % of the stored calls' paid prompt "
                     "tokens: counted at the cached input price")
    return PlannerPlan(
        planner=p.label, name=p.name, backend=backend, model=model, figures=figures,
        calls_how="; ".join(f"{how} ({n} object×task×fault cell{'s' if n != 1 else ''})" for how, n in how_cells.items())
        if how_cells else "no episode to play",
        tokens_how=counter.how, tokens_exact=counter.exact, completion_how=completion_how, samples=samples,
        answer_limit_tokens=limit, reasoning_model=reasoning, reasoning_effort=effort, reasoning_how=reasoning_how,
        cache_how=cache_how, price=price, price_source=prices.source_of(model) if backend not in FREE_BACKENDS else "free",
        cost=cost, notes=notes,
    )


def _no_scores(*_: Any) -> Any:
    raise _Miss


def _closed_form(problem: Problem, name: str, planner: Any, options: dict[str, Any]) -> tuple[float, ...]:
    """The length distribution of an episode of an LLM planner whose LLM adds nothing (module docstring)."""
    if name == "llm+hcm":
        alpha = float(getattr(planner, "alpha", options.get("alpha", 0.9)))
        tie = str(getattr(planner, "tie_break", options.get("tie_break", "random")))
        return steps_distribution(problem, "hcm", alpha, tie)
    return steps_distribution(problem, "none")


def _empirical(lengths: Sequence[int], limit: int) -> tuple[float, ...]:
    out = [0.0] * limit
    for n in lengths:
        out[min(max(n, 1), limit) - 1] += 1.0 / len(lengths)
    return tuple(out)


def _prompt_tokens(problem: Problem, name: str, mode: str, mask: str, backend: str, counter: TokenCounter) -> list[int]:
    """The prompt tokens of step s = 1 … A of an episode: the real prompt with s − 1 entries of history (the object's
    actions in the order the planner's closed form plays them, each a failure; ``mask: tried`` lists the rest)."""
    attributes = list(problem.attributes)
    if name == "llm+hcm":
        hcm = problem.hcm_attributes()
        attributes = [a for a in attributes if a in hcm] + [a for a in attributes if a not in hcm]
    actions = [str(problem.action_for(a)) for a in attributes]
    history = [HistoryEntry(a, False) for a in actions]
    listed = mask == "tried" and backend != "embedded"
    return [counter.count(build_messages(problem.object, problem.task, history[:s], mode, actions[s:] if listed else None))
            for s in range(problem.n_actions)]


def _tails(dist: Sequence[float]) -> list[float]:
    """P(length ≥ s) for s = 1 … A, from P(length = s)."""
    out, total = [0.0] * len(dist), 0.0
    for i in range(len(dist) - 1, -1, -1):
        total += dist[i]
        out[i] = total
    return out


def _episode_figures(
    tails: Sequence[float], prompt: Sequence[int], k: int, replayed: _Replay, per_completion: float, per_reasoning: float,
    limit: int, reasoning: bool,
) -> Figures:
    """One episode's figures: what the cache answered (``replayed``), then the steps after it — each s expected with
    P(the episode reaches s | it passed the replayed steps) under ``tails`` (P(length ≥ s), s = 1 … A), at most all."""
    f = Figures(episodes=1, episodes_cached=int(replayed.complete), calls_cached=replayed.hits,
                prompt_tokens_cached=replayed.prompt, completion_tokens_cached=replayed.completion)
    j, steps = replayed.steps, len(tails)
    if replayed.complete or j >= steps:
        return f
    reach = [t / tails[j] for t in tails[j:]] if tails[j] > 0 else [1.0] + [0.0] * (steps - j - 1)
    f.calls_paid_expected = k * sum(reach) - replayed.extra_hits
    f.calls_paid_worst = k * (steps - j) - replayed.extra_hits
    f.prompt_tokens_paid_expected = sum(r * n for r, n in zip(reach, prompt[j:], strict=True))
    f.prompt_tokens_paid_worst = sum(prompt[j:])
    f.completion_tokens_paid_expected = f.calls_paid_expected * per_completion
    f.completion_tokens_paid_worst = f.calls_paid_worst * limit
    if reasoning:
        f.reasoning_tokens_paid_expected = f.calls_paid_expected * per_reasoning
        f.reasoning_tokens_paid_worst = f.calls_paid_worst * limit
    return f


def _by_model(planners: Iterable[PlannerPlan], prices: PriceTable) -> list[ModelPlan]:
    out: dict[tuple[str, str], ModelPlan] = {}
    for p in planners:
        m = out.get((p.backend, p.model))
        if m is None:
            m = out[(p.backend, p.model)] = ModelPlan(p.backend, p.model, [], Figures(), Cost(), p.price_source)
        m.planners.append(p.planner)
        m.figures.add(p.figures)
        m.cost.add(p.cost)
    return list(out.values())


# ----- text ----------------------------------------------------------------------------------------
def _n(x: float) -> str:
    return f"{round(x):,}"


def _money(x: float | None) -> str:
    return "?" if x is None else f"${x:,.2f}"


def _text(plan: Plan) -> str:
    to_play = plan.episodes_total - plan.episodes_stored
    llm_to_play = plan.episodes_llm - plan.episodes_llm_stored
    where = plan.store or "no store yet"
    lines = [
        f"plan of {plan.experiment} (config {plan.config_hash}); nothing was sent",
        f"episodes: {plan.episodes_total:,} in the grid, {plan.episodes_llm:,} with an LLM; {plan.episodes_stored:,} stored "
        f"({where}); {to_play:,} to play, {llm_to_play:,} of them with an LLM",
    ]
    if plan.spent_before is not None and plan.spent_before.calls:
        s = plan.spent_before
        lines.append(f"paid so far: {s.calls:,} calls, {s.tokens:,} tokens, ${s.cost_usd:,.2f}")
    for p in plan.planners:
        f = p.figures
        lines += ["", f"{p.planner} ({p.backend} {p.model}): {f.episodes:,} episodes to play, "
                  f"{p.samples} sample{'s' if p.samples != 1 else ''} a step"]
        limit = "the step limit" + (f" × {p.samples} samples" if p.samples != 1 else "")
        lines.append(f"  calls: {_n(f.calls_expected)} expected, {_n(f.calls_worst)} at most ({limit}); "
                     f"{f.calls_cached:,} answered by the response cache ({f.episodes_cached:,} whole episodes), "
                     f"{_n(f.calls_paid_expected)} to send")
        lines.append(f"    expected: {p.calls_how}")
        lines.append(f"    cache: {p.cache_how}")
        counted = "counted with" if p.tokens_exact else "counted by"
        lines.append(f"  prompt tokens sent: {_n(f.prompt_tokens_paid_expected)} expected, {_n(f.prompt_tokens_paid_worst)} "
                     f"at most ({counted} {p.tokens_how}); {f.prompt_tokens_cached:,} served by the response cache")
        lines.append(f"  completion tokens: {_n(f.completion_tokens_paid_expected)} expected, "
                     f"{_n(f.completion_tokens_paid_worst)} at most ({p.answer_limit_tokens:,} a call); {p.completion_how}")
        if p.reasoning_model:
            lines.append(f"  reasoning tokens (part of the completion): allowance {p.answer_limit_tokens:,} a call "
                         f"(max_completion_tokens), {_n(f.reasoning_tokens_paid_expected)} expected; {p.reasoning_how}")
        lines.append(f"  cost: {_cost_text(p.cost, p.price, p.price_source)}")
        lines += [f"  note: {n}" for n in p.notes]
    if plan.models:
        lines.append("")
        for m in plan.models:
            f = m.figures
            lines.append(f"{m.backend} {m.model} ({', '.join(m.planners)}): {_n(f.calls_paid_expected)} calls to send "
                         f"({_n(f.calls_paid_worst)} at most), {_n(f.prompt_tokens_paid_expected)} prompt + "
                         f"{_n(f.completion_tokens_paid_expected)} completion tokens expected; {_cost_text(m.cost)}")
        t = plan.total
        unpriced = f" (without {', '.join(plan.cost.unpriced)}: no price)" if plan.cost.unpriced else ""
        expected = _money(_priced(plan, "expected"))
        worst = _money(_priced(plan, "worst"))
        lines.append(f"total: {_n(t.calls_expected)} calls expected ({t.calls_cached:,} from the cache, "
                     f"{_n(t.calls_paid_expected)} to send, {_n(t.calls_paid_worst)} at most); "
                     f"{expected} expected, {worst} at most{unpriced}")
    else:
        lines += ["", "no LLM planner in the grid: nothing to pay"]
    given = f"; given: {', '.join(plan.prices_given)}" if plan.prices_given else ""
    lines.append(f"prices: USD per 1M tokens, list prices on {plan.prices_date}{given} (--price MODEL=IN,OUT[,CACHED] "
                 "or --prices FILE to change them)")
    lines += [f"note: {n}" for n in plan.notes]
    return "\n".join(lines)


def _priced(plan: Plan, which: str) -> float:
    """The total cost of the models with a price."""
    return sum(float(getattr(m.cost, which) or 0.0) for m in plan.models)


def _cost_text(cost: Cost, price: Price | None = None, source: str = "") -> str:
    if cost.expected is None:
        return "; ".join(no_price_hint(m) for m in cost.unpriced)
    at = f" at {price.text()} ({source})" if price is not None else ""
    return f"{_money(cost.expected)} expected, {_money(cost.worst)} at most{at}"


def plan_json_text(plan: Plan) -> str:
    """``experiment plan --json``: the plan as one JSON object."""
    return json.dumps(plan.to_json(), indent=2, sort_keys=False)
