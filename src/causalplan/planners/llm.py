"""The LLM planner ``llm`` (paper §3.2, docs/design.md#llm): the LLM is the policy.

Each step the LLM gets the prompt of Figure 1 / Fig. 8 (:mod:`causalplan.llm.prompts`) and
returns one action, which is executed as is. A repeat, a part not in the object, the wrong
number of parts, the wrong verb or an answer that cannot be parsed is a wasted step
(the environment scores it; the history shows the action as the LLM named it, failed).

Decision log: :class:`~causalplan.planners.record.LLMLog` (the call as an
:class:`~causalplan.planners.record.LLMCall`, and the action executed).

The machinery shared with ``llm+hcm`` (options, backend stack, asking the LLM) is here too, with the
issue-11 options: ``samples: k`` answers per step (:meth:`LLMPolicyBase.ask_all`, one request where the
backend allows it) chosen by ``selection`` (:func:`select_answer`: first, vote, hcm, logprob), ``mask:
tried`` (only untried actions in the schema / prompt) and ``policy: score`` (:meth:`LLMPolicyBase.score`:
p_LLM over every untried action; ``llm`` acts on its argmax).
"""

from __future__ import annotations

import logging
from collections.abc import Collection, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from causalplan.errors import BackendError, ConfigError
from causalplan.llm.backends.base import GenerationSettings, LLMBackend, LLMRequest, LLMResponse, as_backend
from causalplan.llm.parsing import FailureClass, ParsedAnswer, answer_schema, parse_answer
from causalplan.llm.prompts import HistoryEntry, build_messages
from causalplan.llm.resolve import resolve_spec, spec_of, wrap_backend
from causalplan.llm.sampling import candidate_text, generate_many, softmax
from causalplan.objects.attribute import Attribute
from causalplan.planners.base import Decision
from causalplan.planners.greedy import initial_belief
from causalplan.planners.options import DEFAULT_BETA, LOGPROBS, LLMOptions
from causalplan.planners.record import BeliefUpdate, LLMCall, LLMLog, Step
from causalplan.pomdp.actions import Action, AnyAction
from causalplan.pomdp.belief import TIE_BREAKERS, FactoredBelief
from causalplan.pomdp.problem import Problem, StepOutcome
from causalplan.pomdp.reward import StepKind
from causalplan.redact import redact_json

log = logging.getLogger("causalplan.llm")

#: The default of each issue-11 option (settings() lists an option only when it differs).
_OFF: dict[str, Any] = {"samples": 1, "selection": "first", "mask": "none", "policy": "sample", "tau": 1.0}



@dataclass(frozen=True)
class LLMAnswer:
    """One LLM call of a step: the response, the parsed answer, β from it."""

    response: LLMResponse
    parsed: ParsedAnswer
    beta: float
    beta_source: str  # fixed | logprobs | fallback
    sample_index: int

    @property
    def failure(self) -> FailureClass:
        """The answer's class, fixed by the parse (the hybrid may log ``ok-but-overridden`` instead)."""
        return self.parsed.failure

    def log(self, failure: FailureClass | None = None) -> LLMCall:
        r = self.response
        return LLMCall(
            raw=r.text,
            parsed_action=str(self.parsed.action),
            named=self.parsed.named,
            prompt_tokens=r.prompt_tokens,
            completion_tokens=r.completion_tokens,
            cached_prompt_tokens=r.cached_prompt_tokens,
            reasoning_tokens=r.reasoning_tokens,
            usage_estimated=r.usage_estimated,
            latency_s=r.latency_s,
            cache_hit=r.cache_hit,
            cost_usd=r.cost_usd,
            attempts=r.attempts,
            rate_limited=r.rate_limited,
            server_model=r.model or None,
            system_fingerprint=r.system_fingerprint,
            beta=self.beta,
            beta_source=self.beta_source,  # type: ignore[arg-type]
            mean_token_probability=r.mean_token_probability,
            response_format=r.response_format,
            sample_index=self.sample_index,
            finish_reason=r.finish_reason,
            failure=failure or self.failure,
            reasoning=self.parsed.reasoning,
        )


@dataclass(frozen=True)
class Selected:
    """The answer a selection rule picked among a step's k (``index``; None: no valid new answer, and
    ``hcm`` falls back to greedy on B), and the case-2 style belief updates the rule made."""

    index: int | None
    updates: tuple[BeliefUpdate, ...] = ()


def _mtp(answer: LLMAnswer) -> float:
    value = answer.response.mean_token_probability
    return -1.0 if value is None else value


def select_answer(
    answers: Sequence[LLMAnswer],
    rule: str,
    *,
    belief: FactoredBelief | None = None,
    hcm: Collection[Attribute] = (),
) -> Selected:
    """Option ``selection`` over a step's answers. Valid = a valid action not tried before.

    - ``first``: the first answer (the ``samples: 1`` behaviour).
    - ``vote``: the action most valid answers name (ties: the higher mean token probability of
      its answers, then the first named); the first answer when none is valid.
    - ``logprob``: the answer with the highest mean token probability (ties: the first).
    - ``hcm``: every valid answer whose attribute is not in the HCM updates ``belief`` as case 2
      does, B(att) ← (B(att) + β) / 2 (once per answer that names it; the belief is changed in
      place); then the valid answer whose attribute has the highest B (ties: more answers, then
      the first); ``index`` None when none is valid (the caller acts greedily on B).
    """
    if rule == "first" or (len(answers) == 1 and rule != "hcm"):
        return Selected(0)
    valid = [i for i, a in enumerate(answers) if a.parsed.failure is FailureClass.OK_NEW]
    if rule == "logprob":
        return Selected(max(range(len(answers)), key=lambda i: (_mtp(answers[i]), -i)))
    names: dict[str, list[int]] = {}
    for i in valid:
        names.setdefault(str(answers[i].parsed.action), []).append(i)
    if rule == "vote":
        if not valid:
            return Selected(0)
        best = max(names.values(), key=lambda ix: (len(ix), sum(_mtp(answers[i]) for i in ix) / len(ix), -ix[0]))
        return Selected(best[0])
    if rule == "hcm":
        if belief is None:
            raise ValueError("selection hcm needs a belief")
        updates = []
        for i in valid:
            att = answers[i].parsed.attribute
            if att is not None and att in belief and att not in hcm:
                before = belief[att]
                updates.append(BeliefUpdate(attribute=att.label, before=before, after=belief.average_with(att, answers[i].beta)))
        live = [i for i in valid if answers[i].parsed.attribute in belief]
        if not live:
            return Selected(None, tuple(updates))
        count = {i: len(names[str(answers[i].parsed.action)]) for i in live}
        best_i = max(live, key=lambda i: (belief[answers[i].parsed.attribute], count[i], -i))  # type: ignore[index]
        return Selected(best_i, tuple(updates))
    raise ValueError(f"unknown selection {rule!r}")


class LLMPlannerBase:
    """Options shared by ``llm`` and ``llm+hcm``: :class:`~causalplan.planners.options.LLMOptions`
    (``llm``, ``beta``, ``alpha``, ``temperature``, ``constrained``, ``max_tokens``, ``step_timeout_s``,
    ``retries``, ``cache``, ``cache_path``, ``reasoning_max_chars``, ``tie_break``), plus the options
    the backend ``llm`` names declares (:mod:`causalplan.llm.backends.registry`), which this planner
    passes on without knowing them: they are stored in its settings (``backend_options``) and the
    response cache keys on them. ``llm`` may also be a backend object. ``name`` (not an option)
    renames the planner.
    """

    name = "llm"
    options_model: type[LLMOptions] = LLMOptions  # llm+hcm: HybridOptions (adds evolve)

    def __init__(self, llm: str | LLMBackend | None = None, *, name: str | None = None, **options: Any):
        if name is not None:
            self.name = name
        if llm is not None:
            options["llm"] = llm
        owner = f"planner {self.name}"
        o = self.options_model.validated(owner, options)
        backend_opts = o.backend_options(owner)
        self.evolve: bool = bool(getattr(o, "evolve", False))
        self.evolve_weight: float = float(getattr(o, "evolve_weight", 2.0))
        self.beta: float | str = o.beta
        self.alpha: float = o.alpha
        self.temperature = o.temperature
        self.tie_break: str = o.tie_break
        self.max_tokens = o.max_tokens
        self.step_timeout_s = o.step_timeout_s
        self.reasoning_max_chars = o.reasoning_max_chars
        self.reasoning: str = o.reasoning
        self.samples: int = o.samples
        self.selection: str = o.selection
        self.mask: str = o.mask
        self.policy: str = o.policy
        self.tau: float = o.tau
        self.cache_path = o.cache_path
        resolved = resolve_spec(o.llm, owner, **backend_opts)
        raw = resolved.backend
        self.llm_spec = o.llm if isinstance(o.llm, str) else spec_of(raw)
        #: the backend's declared options (defaults included), as stored in the settings
        self.backend_options: dict[str, Any] = resolved.declared_options()
        self.constrained = raw.capabilities.constrained if o.constrained is None else o.constrained
        self.cache = (raw.name != "scripted") if o.cache is None else o.cache
        self.logprobs_fallback: bool = o.logprobs_fallback
        self.backend: LLMBackend = wrap_backend(
            raw, cache=self.cache, cache_path=o.cache_path, retries=o.retries, step_timeout_s=o.step_timeout_s,
            require_logprobs=o.beta == LOGPROBS and not o.logprobs_fallback,  # β from logprobs never falls back to 0.7 unasked
            key_options=resolved.cache_options(), key_plugin=resolved.cache_plugin(),
        )
        # policy score asks the backend itself (scores are neither cached nor retried)
        self.scorer: Any = raw.score_candidates if o.policy == "score" else None
        if o.policy == "score" and not raw.capabilities.scoring:
            raise ConfigError(
                f"{owner}: option policy=score: the {raw.name} backend cannot score "
                "candidate actions (it returns no prompt logprobs); use the embedded model (llm: smollm2) or policy=sample"
            )
        if o.selection == "product" and self.options_model is LLMOptions:
            raise ConfigError(f"{owner}: option selection=product: llm+hcm only (llm acts on argmax p_LLM with policy=score)")

    @property
    def backend(self) -> LLMBackend:
        """The wrapped backend the policies ask (one set from outside, e.g. a replay, is adapted to the protocol)."""
        return self._backend

    @backend.setter
    def backend(self, value: object) -> None:
        self._backend = as_backend(value)

    @property
    def answer_max_tokens(self) -> int:
        """The answer token limit sent: the ``max_tokens`` option, else the backend's default
        (:data:`~causalplan.llm.backends.base.DEFAULT_MAX_TOKENS`, more for reasoning models)."""
        return self.max_tokens if self.max_tokens is not None else self.backend.capabilities.max_tokens

    def settings(self) -> dict[str, Any]:
        return {
            "llm": self.llm_spec,
            "backend": self.backend.name,
            "model": self.backend.model,
            "beta": self.beta,
            "alpha": self.alpha,
            "temperature": self.temperature,
            "constrained": self.constrained,
            "tie_break": self.tie_break,
            "cache": self.cache,
            "cache_path": self.cache_path,
            "max_tokens": self.answer_max_tokens,
            "reasoning_max_chars": self.reasoning_max_chars if self.constrained else None,
            "reasoning": self.reasoning,
            "backend_options": redact_json(self.backend_options),  # no credentials (a base_url with user:pass@)
            "backend_identity": self.backend.identity,
            # samples, selection and policy score, only when set (the paper's behaviour keeps the settings it had)
            **{k: v for k, v in (("samples", self.samples), ("selection", self.selection), ("mask", self.mask),
                                 ("policy", self.policy), ("tau", self.tau)) if v != _OFF[k]},
            **({"logprobs_fallback": True} if self.logprobs_fallback else {}),
        }


class LLMPolicyBase:
    """Asks the LLM for the next action; keeps the prompt history and the tried attributes."""

    def __init__(self, planner: LLMPlannerBase, problem: Problem, rng: np.random.Generator):
        self.planner = planner
        self.problem = problem
        self.rng = rng
        # The sample index comes from the episode's rng: another seed → another sample of
        # every prompt; the same seed → the same cache keys, so a rerun replays the cache.
        self.sample_index = int(rng.integers(2**31 - 1))
        self.history: list[HistoryEntry] = []
        self.tried: set[Attribute] = set()
        self.schema = answer_schema(problem, planner.reasoning_max_chars, planner.reasoning) if planner.constrained else None
        self._warned_beta = False

    def ask(self) -> LLMAnswer:
        """One answer (``samples: 1``, the paper's step)."""
        request = self._request(0)
        return self._answer(self.planner.backend.generate(request), request.sample_index)

    def ask_all(self) -> list[LLMAnswer]:
        """The step's k answers (option ``samples``), asked for together (:func:`~causalplan.llm.sampling.generate_many`:
        one ``n = k`` request where the backend allows it, else k calls). Sample i has the
        sample index ``episode index + i`` (its own cache entry; sample 0 is the ``samples: 1`` request)."""
        k = self.planner.samples
        if k == 1:
            return [self.ask()]
        requests = [self._request(i) for i in range(k)]
        responses = generate_many(self.planner.backend, requests)
        return [self._answer(r, q.sample_index) for r, q in zip(responses, requests, strict=True)]

    def score(self) -> tuple[LLMAnswer, list[Action], list[float]]:
        """Option ``policy: score``: p_LLM over every untried action — the softmax over the candidates
        of each action's answer-text log-likelihood given the prompt (``reasoning: none`` format,
        :func:`~causalplan.llm.sampling.candidate_text`) — and the answer of its argmax (ties: the first)."""
        p = self.planner
        actions = [self.problem.action_for(a) for a in self.problem.attributes if a not in self.tried]
        texts = [candidate_text(a.verb, a.attribute.parts) for a in actions]
        messages = build_messages(self.problem.object, self.problem.task, self.history, "none")
        scores = p.scorer(messages, texts)
        probs = softmax(scores.logliks)
        best = max(range(len(actions)), key=lambda i: (probs[i], -i))
        response = LLMResponse(
            text=texts[best], model=p.backend.model, prompt_tokens=scores.prompt_tokens,
            completion_tokens=max(0, scores.evaluated_tokens - (scores.prompt_tokens - scores.cached_prompt_tokens)),
            cached_prompt_tokens=scores.cached_prompt_tokens, latency_s=scores.latency_s, finish_reason="scored",
            response_format="score",
        )
        parsed = parse_answer(response.text, self.problem, self.tried, finish_reason=response.finish_reason)
        beta = probs[best] if p.beta == LOGPROBS else float(p.beta)
        answer = LLMAnswer(response, parsed, beta, LOGPROBS if p.beta == LOGPROBS else "fixed", self.sample_index)
        return answer, actions, probs

    def _request(self, i: int) -> LLMRequest:
        p = self.planner
        # β from logprobs, or a selection rule that reads the mean token probability of k > 1 answers
        want_logprobs = p.beta == LOGPROBS or (p.samples > 1 and p.selection in ("vote", "logprob"))
        sample_index = (self.sample_index + i) % (2**31 - 1)
        schema, listed = self.schema, None
        if p.mask == "tried":  # only untried actions: in the answer schema, and listed in a remote prompt
            untried = [a for a in self.problem.attributes if a not in self.tried]
            if self.schema is not None:
                schema = answer_schema(self.problem, p.reasoning_max_chars, p.reasoning, untried=set(untried))
            if p.backend.name != "embedded":
                listed = [str(self.problem.action_for(a)) for a in untried]
        settings = GenerationSettings(
            temperature=p.temperature,
            max_tokens=p.answer_max_tokens,
            logprobs=want_logprobs,
            response_schema=schema,
            seed=(sample_index + len(self.history)) % (2**31 - 1),
        )
        return LLMRequest(
            messages=build_messages(self.problem.object, self.problem.task, self.history, p.reasoning, listed),
            settings=settings,
            sample_index=sample_index,
            step=len(self.history),
        )

    def _answer(self, response: LLMResponse, sample_index: int) -> LLMAnswer:
        p = self.planner
        parsed = parse_answer(response.text, self.problem, self.tried, finish_reason=response.finish_reason)
        if p.beta != LOGPROBS:
            beta, source = float(p.beta), "fixed"
        elif response.mean_token_probability is not None:
            beta, source = response.mean_token_probability, LOGPROBS
        elif not p.logprobs_fallback:  # only a cached answer gets here (the backend stack refuses the rest)
            raise BackendError(
                f"step {len(self.history) + 1}: the answer has no usable token log-probabilities, which beta: logprobs "
                "needs (a cached answer of a run that allowed the fallback?); set logprobs_fallback: true, or cache: false"
            )
        else:
            if not self._warned_beta:
                log.warning("beta='logprobs' but the backend returned no logprobs; using beta=%s", DEFAULT_BETA)
                self._warned_beta = True
            beta, source = DEFAULT_BETA, "fallback"
        return LLMAnswer(response, parsed, beta, source, sample_index)

    def record(self, action_text: str, action: Action | None, outcome: StepOutcome) -> None:
        self.history.append(HistoryEntry(action_text, outcome.observation))
        if action is not None and outcome.kind == StepKind.NEW:
            self.tried.add(action.attribute)


class LLMPolicy(LLMPolicyBase):
    def __init__(self, planner: LLMPlannerBase, problem: Problem, rng: np.random.Generator):
        super().__init__(planner, problem, rng)
        # selection hcm: B, the HCM prior updated by the answers (never stored: llm has no belief of its own)
        self.belief = initial_belief(problem, "hcm", planner.alpha) if planner.selection == "hcm" else None
        self.hcm = problem.hcm_attributes() if self.belief is not None else frozenset()
        self.tie_break = TIE_BREAKERS[planner.tie_break]

    def decide(self, history: Sequence[Step]) -> Decision:
        p = self.planner
        if p.scorer is not None:  # policy score: act on argmax p_LLM
            scored, actions, probs = self.score()
            info = LLMLog(llm=scored.log(), final_action=str(scored.parsed.action),
                          distribution=distribution(actions, probs), selection="argmax p_LLM")
            return Decision(scored.parsed.action, info)
        answers = self.ask_all()
        chosen = select_answer(answers, p.selection, belief=self.belief, hcm=self.hcm)
        answer = answers[chosen.index if chosen.index is not None else 0]
        action: AnyAction = answer.parsed.action
        if chosen.index is None and self.belief is not None:  # hcm, no valid new answer: greedy on B
            action = self.problem.action_for(self.belief.greedy(self.rng, self.tie_break))
        several = len(answers) > 1
        info = LLMLog(
            llm=answer.log(),
            final_action=str(action),
            samples=[a.log() for a in answers] if several else [],
            selection=p.selection if several or p.selection != "first" else None,
        )
        return Decision(action, info)

    def observe(self, decision: Decision, outcome: StepOutcome) -> None:
        action = decision.action if isinstance(decision.action, Action) else None
        text = str(action) if action is not None else _invalid_text(decision)
        if self.belief is not None and action is not None and outcome.kind == StepKind.NEW:
            self.belief.filter(action.attribute)
        self.record(text, action, outcome)


def distribution(actions: Sequence[Action], probs: Sequence[float]) -> dict[str, float]:
    """p_LLM as logged: action text → probability (6 decimals)."""
    return {str(a): round(q, 6) for a, q in zip(actions, probs, strict=True)}


def _invalid_text(decision: Decision) -> str:
    """How the history shows an invalid answer: the action as named, else a placeholder."""
    named = decision.info.llm.named if isinstance(decision.info, LLMLog) else None
    if named:
        return named
    reason = getattr(decision.action, "reason", "invalid")
    if reason == FailureClass.EMPTY:  # the prompt's word for it since before the class existed (same prompts, same cache keys)
        reason = FailureClass.UNPARSEABLE
    return f"(no valid action: {reason})"


class LLMPlanner(LLMPlannerBase):
    """``llm``: the LLM's action, executed as is (paper §3.2)."""

    name = "llm"

    def start(self, problem: Problem, rng: np.random.Generator) -> LLMPolicy:
        return LLMPolicy(self, problem, rng)

    def settings(self) -> dict[str, Any]:
        s = super().settings()
        s.pop("alpha")
        s.pop("tie_break")
        return s
