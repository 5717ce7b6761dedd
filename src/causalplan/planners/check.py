"""The plugin checker, as Gymnasium's ``check_env``: :func:`check_plugin` (``causalplan plugins check NAME``).

It plays a planner — or, for an LLM backend, the ``llm+hcm`` planner asking it — on every problem of one object
(assembly, and troubleshooting at each fault) and reports one line per check:

- **declaration** — the options model can be read, and every option has a description;
- **builds** — the planner is built from its options, and ``settings()`` is plain JSON (no NaN, no numpy
  value, no object that would be stored as its ``str``);
- **plays** — every episode plays to its end; each decision is a ``Decision`` whose action is an ``Action``
  (or an ``InvalidAction``, which only an LLM's answer may be); a planner without an LLM acts only on actions of
  the task (a repeated action is a warning: a wasted step);
- **records** — each episode's record is JSON and reads back the same;
- **same twice** — the same seed plays the same again, the second time in a fresh interpreter with another
  ``PYTHONHASHSEED`` (a set's or a dict of strings' order, the global ``random`` module, anything not drawn from
  the episode's generator shows); with an LLM, the second play's answers all come from the response cache the
  first filled (its keys are the same in another process);
- **bad options** — an unknown option and a value of the wrong kind (or out of range) for each option are
  refused in one line naming the option, before anything is built;
- **cache key** (LLM backends, and LLM planners) — the planner hands the backend's declared options and the
  plugin's distribution to the response cache, each option that is not operational, changed, changes the key,
  and the same options give the same key.

The checks play ``2 ×`` (1 + the object's faults) episodes: with an LLM that costs what those steps cost the first
time (the response cache, in a temporary file, answers the second play).
"""

from __future__ import annotations

import enum
import json
import math
import os
import pickle
import subprocess
import sys
import tempfile
import types
import typing
from collections.abc import Iterator, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

import numpy as np

from causalplan.errors import ConfigError, UnknownPlannerError, plural
from causalplan.llm.backends.base import LLMRequest, Message
from causalplan.llm.backends.registry import BACKENDS, BackendInfo, ResolvedBackend, backend_options, match_spec
from causalplan.llm.cache import CachedBackend
from causalplan.objects import load_object
from causalplan.options import Options, operational_fields, option_bounds, option_kinds
from causalplan.planners.base import Decision, Planner, Policy
from causalplan.planners.info import PlannerInfo
from causalplan.planners.record import EpisodeRecord, Step
from causalplan.planners.registry import REGISTRY, install_registrations, planner_info, runtime_registrations
from causalplan.planners.run import run_episode
from causalplan.plugins import Registry
from causalplan.pomdp import make_problems
from causalplan.pomdp.actions import Action, InvalidAction
from causalplan.pomdp.problem import Problem, StepOutcome
from causalplan.pomdp.reward import StepKind

Status = Literal["ok", "warn", "fail"]
Kind = Literal["planner", "backend"]

#: The planner that plays an LLM backend under check.
BACKEND_PLAYER = "llm+hcm"
#: Record fields that differ between two plays of one episode by nature (times, the cache's part, retries).
VOLATILE = frozenset({"elapsed_s", "planner_s", "llm_s", "latency_s", "cache_hit", "cost_usd", "attempts",
                      "rate_limited", "cached_prompt_tokens", "created_at"})
#: The fields of a record and of a step a difference is looked for in first (the steps, and what was done there).
FIRST = ("steps", "action", "step")
#: The request whose cache key the key checks compare.
KEY_REQUEST = LLMRequest(messages=(Message(role="user", content="causalplan plugins check"),))
#: A name no option has.
UNKNOWN_OPTION = "no_such_option"


@dataclass(frozen=True)
class Finding:
    """One check's outcome: ``ok``, ``warn`` (works, but worth a look) or ``fail``, and its line."""

    status: Status
    check: str
    line: str


@dataclass
class PluginCheck:
    """What :func:`check_plugin` found about one planner or LLM backend."""

    name: str
    kind: Kind
    subject: str  # "planner thompson (causalplan-thompson 0.1.0)"
    findings: list[Finding] = field(default_factory=list)

    @property
    def ok(self) -> bool:
        """No check failed (warnings allowed)."""
        return not self.failures

    @property
    def failures(self) -> list[Finding]:
        return [f for f in self.findings if f.status == "fail"]

    def text(self) -> str:
        """The report: one line per check, then the verdict."""
        marks = {"ok": "ok  ", "warn": "warn", "fail": "FAIL"}
        lines = [f"{marks[f.status]}  {f.check}: {f.line}" for f in self.findings]
        failed = len(self.failures)
        verdict = (f"{self.subject}: {failed} of {len(self.findings)} checks failed" if failed
                   else f"{self.subject}: {len(self.findings)} checks passed")
        return "\n".join([*lines, verdict])

    def add(self, status: Status, check: str, line: str) -> None:
        self.findings.append(Finding(status, check, line))


def check_plugin(
    name: str,
    *,
    llm: str | None = None,
    options: Mapping[str, Any] | None = None,
    object_ref: str = "wall_lamp",
    seed: int = 0,
    kind: Kind | None = None,
) -> PluginCheck:
    """Check the planner or LLM backend ``name`` (a qualified name too); see the module docstring.

    ``llm``: for a backend whose spec forms take a value (``table:FILE``), the spec to play it with (an LLM planner
    takes it as its ``llm`` option); ``options``: options to play with (a planner's, or the backend's beside
    ``llm+hcm``'s); ``object_ref``: the object whose problems are played; ``kind``: ``planner`` or ``backend`` when
    both are so named. A name, spec or option that cannot be used is a :class:`~causalplan.errors.ConfigError`
    (bad input); what the plugin gets wrong is a failed check in the result."""
    kind = kind or _kind_of(name)
    given = dict(options or {})
    with tempfile.TemporaryDirectory(prefix="causalplan-check-") as tmp:
        cache = {"cache": True, "cache_path": str(Path(tmp) / "cache.sqlite")}  # never the user's cache
        backend: BackendInfo | None = None
        if kind == "backend":
            backend = BACKENDS.get(name)
            if backend is None:
                raise ConfigError(BACKENDS.unknown(name))
            player = planner_info(BACKEND_PLAYER)
            report = PluginCheck(backend.name, "backend", _subject("LLM backend", BACKENDS, backend.name))
            play = {**given, "llm": _spec_for(backend, llm), **cache}
        else:
            player = planner_info(name)
            report = PluginCheck(player.name, "planner", _subject("planner", REGISTRY, player.name))
            play = {**given, **({"llm": llm} if llm is not None else {})}
            if player.llm:
                play.update({k: v for k, v in cache.items() if player.declares(k) and k not in play})
        _Checker(report, player, play, object_ref, seed, Path(tmp)).run(backend)
    return report


def _kind_of(name: str) -> Kind:
    planner = REGISTRY.get(name) is not None
    backend = BACKENDS.get(name) is not None
    if planner and backend:
        raise ConfigError(f"both a planner and an LLM backend are named {name!r}: say which (--kind planner or --kind backend)")
    if backend:
        return "backend"
    if planner:
        return "planner"
    raise UnknownPlannerError(f"{REGISTRY.unknown(name)}; nor is it an LLM backend (causalplan backends lists them)")


def _subject(kind: str, registry: Registry[Any], name: str) -> str:
    """``planner thompson (causalplan-thompson 0.1.0)``, ``… (built in)``, ``… (registered at run time)``."""
    dist = registry.distribution(name)
    where = f"{dist[0]} {dist[1]}" if dist else "built in" if name in registry.builtin else "registered at run time"
    return f"{kind} {name} ({where})"


def _spec_for(info: BackendInfo, llm: str | None) -> str:
    """The spec to play backend ``info`` with: ``llm``, or its one form that takes no value."""
    if llm is None:
        fixed = [f.form for f in info.forms if f.literal_length == len(f.form)]
        if not fixed:
            raise ConfigError(f"LLM backend {info.name}: give the spec to play it with, --llm "
                              f"{' or '.join(f.form for f in info.forms)}")
        llm = fixed[0]
    matched = match_spec(llm)[0]
    if matched.name != info.name:
        raise ConfigError(f"--llm {llm!r} is the LLM backend {matched.name}, not {info.name}")
    return llm


def _declaration(report: PluginCheck, info: PlannerInfo | BackendInfo) -> bool:
    """The options model can be read; every option has a description. False: nothing else can be checked."""
    try:
        model = info.declared if isinstance(info, PlannerInfo) else info.options
    except ConfigError as exc:
        report.add("fail", "declaration", str(exc))
        return False
    names = list(model.model_fields)
    bare = [n for n, f in model.model_fields.items() if not (f.description or "").strip()]
    what = f"{plural(len(names), 'option')} ({', '.join(names)})" if names else "no options"
    if isinstance(info, PlannerInfo) and model is not info.options:
        report.add("warn", "declaration", f"{what}, read from the factory's signature: declare an Options model "
                                          "to give them ranges and descriptions")
    elif bare:
        report.add("warn", "declaration", f"{what}; without a description (what the listing shows): {', '.join(bare)}")
    else:
        report.add("ok", "declaration", f"{what}, each with a description" if names else what)
    return True


# ----- playing ---------------------------------------------------------------------------------------
class PluginFault(Exception):
    """What a policy did that the episode loop cannot take (the message is its one line)."""


class _WatchedPolicy:
    """A policy whose decisions are checked for their types before the environment sees them."""

    def __init__(self, inner: Policy):
        self.inner = inner

    @property
    def belief(self) -> Any:
        return getattr(self.inner, "belief", None)

    def decide(self, history: Sequence[Step]) -> Decision:
        decision = self.inner.decide(history)
        if not isinstance(decision, Decision):
            raise PluginFault(f"decide() returned a {type(decision).__name__}, not a causalplan.planners.base.Decision")
        if not isinstance(decision.action, Action | InvalidAction):
            raise PluginFault(f"decide() gave the action {decision.action!r} ({type(decision.action).__name__}), not an "
                              "Action: use problem.action_for(attribute)")
        return decision

    def observe(self, decision: Decision, outcome: StepOutcome) -> None:
        self.inner.observe(decision, outcome)


class _WatchedPlanner:
    """A planner whose policies are watched (:class:`_WatchedPolicy`); its name and settings are the planner's."""

    def __init__(self, inner: Planner):
        self.inner = inner
        self.name = inner.name

    def start(self, problem: Problem, rng: np.random.Generator) -> _WatchedPolicy:
        return _WatchedPolicy(self.inner.start(problem, rng))

    def settings(self) -> dict[str, Any]:
        return self.inner.settings()


def problems_of(object_ref: str) -> list[Problem]:
    """Every problem of the object: assembly, then troubleshooting at each fault."""
    obj = load_object(object_ref)
    return [*make_problems(obj, "assembly"), *make_problems(obj, "troubleshooting")]


def play_all(info: PlannerInfo, options: Mapping[str, Any], object_ref: str, seed: int) -> list[EpisodeRecord]:
    """Each problem of the object played once with a fresh planner (:class:`PluginFault` for a bad decision)."""
    records = []
    for problem in problems_of(object_ref):
        planner = info.build(dict(options))
        records.append(run_episode(problem, _WatchedPlanner(planner), seed))
    return records


def comparable(record: EpisodeRecord) -> Any:
    """A record's JSON form without what differs between two plays by nature (:data:`VOLATILE`)."""
    return _drop(record.to_dict())


def _drop(value: Any) -> Any:
    if isinstance(value, dict):
        return {k: _drop(v) for k, v in value.items() if k not in VOLATILE}
    if isinstance(value, list):
        return [_drop(v) for v in value]
    return value


def first_difference(a: Any, b: Any, path: str = "") -> str | None:
    """Where two JSON values first differ (``steps[3].action: 'Replace(Cord)' then 'Replace(Lightbulb)'``)."""
    if isinstance(a, dict) and isinstance(b, dict):
        for key in sorted(set(a) | set(b), key=lambda k: (k not in FIRST, FIRST.index(k) if k in FIRST else 0, k)):
            found = first_difference(a.get(key), b.get(key), f"{path}.{key}" if path else key)
            if found is not None:
                return found
        return None
    if isinstance(a, list) and isinstance(b, list):
        for i, (x, y) in enumerate(zip(a, b, strict=False)):
            found = first_difference(x, y, f"{path}[{i}]")
            if found is not None:
                return found
        return None if len(a) == len(b) else f"{path}: {len(a)} then {len(b)} entries"
    if a != b:
        return f"{path}: {_short(a)} then {_short(b)}"
    return None


def _short(value: Any) -> str:
    text = json.dumps(value, ensure_ascii=False)
    return text if len(text) <= 80 else text[:77] + "..."


def replay_stdin() -> None:
    """The second play, in a fresh interpreter: a pickled (sys.path, registrations, declaration, options, object,
    seed) on stdin; on stdout one JSON line: ``{"records": [...], "hits": [...]}`` (each record
    :func:`comparable`, and its calls' cache hits), ``{"error": LINE}`` (the play raised) or
    ``{"unavailable": LINE}`` (the plugin cannot be loaded here)."""
    try:
        sys_path, inner = pickle.loads(sys.stdin.buffer.read())
        sys.path[:] = sys_path  # first: the declaration's modules are found on the caller's sys.path
        registrations, info, options, object_ref, seed = pickle.loads(inner)
        install_registrations(registrations)
    except Exception as exc:  # a registration made where no other process can import it
        out: dict[str, Any] = {"unavailable": f"{type(exc).__name__}: {exc}"}
    else:
        try:
            records = play_all(info, options, object_ref, seed)
            out = {"records": [comparable(r) for r in records], "hits": [_hits(r) for r in records]}
        except Exception as exc:  # the plugin's fault, reported as a line by the parent
            out = {"error": f"{type(exc).__name__}: {exc}"}
    sys.stdout.write(json.dumps(out) + "\n")


def _hits(record: EpisodeRecord) -> list[bool]:
    """Whether each LLM call of the record was a cache hit."""
    return [bool(c.get("cache_hit")) for s in record.to_dict()["steps"] for c in _calls(s.get("info") or {})]


def _calls(log: Mapping[str, Any]) -> list[Mapping[str, Any]]:
    samples = log.get("samples")
    if samples:
        return list(samples)
    call = log.get("llm")
    return [call] if isinstance(call, Mapping) else []


def _fresh_play(info: PlannerInfo, options: Mapping[str, Any], object_ref: str, seed: int) -> dict[str, Any]:
    """:func:`replay_stdin` in a new interpreter with another hash seed: its answer (``unavailable`` also when the
    declaration cannot be handed to it)."""
    try:
        inner = pickle.dumps((runtime_registrations(), info, dict(options), object_ref, seed))
        payload = pickle.dumps((list(sys.path), inner))
    except Exception as exc:  # a factory or options model defined where pickle cannot name it
        return {"unavailable": f"{type(exc).__name__}: {exc}"}
    mine = os.environ.get("PYTHONHASHSEED", "")
    env = {**os.environ, "PYTHONHASHSEED": "1" if mine != "1" else "2"}
    done = subprocess.run([sys.executable, "-c", "from causalplan.planners.check import replay_stdin; replay_stdin()"],
                          input=payload, capture_output=True, env=env, check=False)
    lines = done.stdout.decode("utf-8", "replace").strip().splitlines()
    try:
        answer = json.loads(lines[-1]) if lines else None
    except ValueError:
        answer = None
    if not isinstance(answer, dict):
        last = done.stderr.decode("utf-8", "replace").strip().splitlines()
        return {"error": f"the fresh interpreter ended with status {done.returncode}" + (f": {last[-1]}" if last else "")}
    return answer


def full_validation(info: PlannerInfo, options: Mapping[str, Any]) -> None:
    """The options checked as building the planner checks them, its LLM backend's included (ConfigError)."""
    validated = info.validate(options)
    backend = getattr(validated, "backend_options", None)
    if callable(backend):
        backend(info.owner)


# ----- the checks ------------------------------------------------------------------------------------
class _Checker:
    def __init__(self, report: PluginCheck, player: PlannerInfo, options: dict[str, Any], object_ref: str, seed: int,
                 tmp: Path):
        self.report, self.player, self.options = report, player, options
        self.object_ref, self.seed, self.tmp = object_ref, seed, tmp

    def run(self, backend: BackendInfo | None) -> None:
        if not _declaration(self.report, backend if backend is not None else self.player):
            return
        planner = self.builds()
        if planner is None:
            return
        records = self.plays()
        if records is not None:
            self.actions(records)
            self.records(records)
            self.same_twice(records)
        self.bad_options(backend)
        spec = self.player.llm_spec(self.options) if self.player.llm else None
        if spec is not None:
            self.cache_key(planner, spec)

    def builds(self) -> Planner | None:
        full_validation(self.player, self.options)  # an option given that cannot be used: bad input (ConfigError)
        try:
            planner = self.player.build(dict(self.options))
        except Exception as exc:  # the options were good: what building them raises is the plugin's
            self.report.add("fail", "builds", f"building {self.player.owner} raised {type(exc).__name__}: {exc}")
            return None
        try:
            settings = planner.settings()
            if not isinstance(settings, dict):
                raise TypeError(f"it is a {type(settings).__name__}, not a dict")
            text = json.dumps(settings, allow_nan=False, sort_keys=True)
        except Exception as exc:
            self.report.add("fail", "builds", f"settings() is not plain JSON ({type(exc).__name__}: {exc}); what JSON "
                                              "cannot hold is stored as its str(), and lost")
            return planner
        self.report.add("ok", "builds", f"settings() is JSON: {_cut(text)}")
        return planner

    def plays(self) -> list[EpisodeRecord] | None:
        problems = problems_of(self.object_ref)
        try:
            records = play_all(self.player, self.options, self.object_ref, self.seed)
        except PluginFault as exc:
            self.report.add("fail", "plays", str(exc))
            return None
        except Exception as exc:  # whatever a plugin raises mid-episode is its fault, said in one line
            self.report.add("fail", "plays", f"an episode raised {type(exc).__name__}: {exc}")
            return None
        steps = sum(r.n_steps for r in records)
        solved = sum(r.terminal for r in records)
        faults = ", ".join(p.fault.label for p in problems if p.fault is not None)
        names = f"{problems[0].object.name}: assembly" + (f", troubleshooting at {faults}" if faults else "")
        self.report.add("ok", "plays", f"{plural(len(records), 'episode')} with seed {self.seed} ({names}): "
                                       f"{plural(steps, 'step')}, {solved} solved")
        return records

    def actions(self, records: list[EpisodeRecord]) -> None:
        invalid = [(r, s) for r in records for s in r.steps if s.kind == StepKind.INVALID]
        repeats = sum(s.kind == StepKind.REPEAT for r in records for s in r.steps)
        steps = sum(len(r.steps) for r in records)
        if invalid and not self.player.llm:
            r, s = invalid[0]
            self.report.add("fail", "actions", f"{len(invalid)} of {steps} actions are not actions of the task, the "
                                               f"first {s.action} at step {s.step} of {r.object} {r.task}: act on "
                                               "problem.attributes through problem.action_for")
        elif repeats and not self.player.llm:
            self.report.add("warn", "actions", f"{repeats} of {steps} actions repeat an earlier one (a wasted step each)")
        elif self.player.llm:
            self.report.add("ok", "actions", f"every decision is an Action; {steps - len(invalid) - repeats} of {steps} "
                                             f"answers named a new action of the task ({len(invalid)} invalid, "
                                             f"{repeats} repeated: the LLM's, counted as the paper does)")
        else:
            self.report.add("ok", "actions", f"all {steps} actions are actions of the task, none repeated")

    def records(self, records: list[EpisodeRecord]) -> None:
        for r in records:
            try:
                text = json.dumps(r.to_dict(), allow_nan=False, sort_keys=True)
                back = EpisodeRecord.from_row(json.loads(text))
            except Exception as exc:
                self.report.add("fail", "records", f"the record of {r.object} {r.task} is not JSON "
                                                   f"({type(exc).__name__}: {_cut(str(exc))}): a decision log holds what "
                                                   "JSON cannot (numpy values, NaN, objects)")
                return
            again = first_difference(json.loads(back.to_json()), json.loads(text))
            if again is not None:
                self.report.add("fail", "records", f"the record of {r.object} {r.task} does not read back the same "
                                                   f"({again})")
                return
        self.report.add("ok", "records", f"{len(records)} records are JSON and read back the same")

    def same_twice(self, records: list[EpisodeRecord]) -> None:
        answer = _fresh_play(self.player, self.options, self.object_ref, self.seed)
        where = "in a fresh interpreter with another hash seed"
        if "error" in answer:
            self.report.add("fail", "same twice", f"the second play, {where}, raised {answer['error']}")
            return
        if "unavailable" in answer:  # a registration a new interpreter cannot import (made in __main__): here again
            where = f"in this process (a fresh interpreter cannot load it: {_cut(str(answer['unavailable']))})"
            try:
                again = play_all(self.player, self.options, self.object_ref, self.seed)
            except Exception as exc:
                self.report.add("fail", "same twice", f"the second play raised {type(exc).__name__}: {exc}")
                return
            answer = {"records": [comparable(r) for r in again], "hits": [_hits(r) for r in again]}
        for a, b, r in zip([comparable(r) for r in records], answer["records"], records, strict=True):
            diff = first_difference(a, b)
            if diff is not None:
                at = f" at {r.fault}" if r.fault else ""
                self.report.add("fail", "same twice", f"seed {self.seed} played {r.object} {r.task}{at} otherwise the "
                                                      f"second time, {where}: {diff}; draw every random choice from "
                                                      "the episode's rng, never from random, a set's order or the clock")
                return
        calls = sum(len(hits) for hits in answer["hits"])
        misses = sum(not h for hits in answer["hits"] for h in hits)
        if misses:
            self.report.add("fail", "same twice", f"{misses} of {calls} answers of the second play were not found in the "
                                                  "response cache the first play filled: a request's key changed "
                                                  "between the plays (an identity or option value that differs per "
                                                  "process?)")
            return
        served = f"; all {calls} answers from the response cache" if calls else ""
        self.report.add("ok", "same twice", f"the same seed plays the same {len(records)} episodes again {where}{served}")

    def bad_options(self, backend: BackendInfo | None) -> None:
        model = backend.options if backend is not None else self.player.declared
        accepted: list[str] = []
        loose: list[str] = []
        refused: list[str] = []
        trials = [(UNKNOWN_OPTION, 1)] + [(n, v) for n in model.model_fields for v in _bad_values(model, n)]
        for name, value in trials:
            if name != UNKNOWN_OPTION and Any in option_kinds(model.model_fields[name].annotation):
                if name not in loose:
                    loose.append(name)
                continue
            try:
                full_validation(self.player, {**self.options, name: value})
            except ConfigError as exc:
                line = str(exc)
                if "\n" in line or name not in line:
                    accepted.append(f"{name}={value!r} is refused, but not in one line naming it ({_cut(line)})")
                elif name != UNKNOWN_OPTION and name not in refused:
                    refused.append(name)
                continue
            except Exception as exc:  # a validator of the plugin's that raises what pydantic does not catch
                accepted.append(f"{name}={value!r} raised {type(exc).__name__} instead of a one-line error")
                continue
            accepted.append(f"{name}={value!r} is accepted")
        if accepted:
            self.report.add("fail", "bad options", f"{'; '.join(accepted[:3])}: declare each option's type and range "
                                                   "in the Options model")
            return
        line = (f"refused in one line: an unknown option, and a wrong value of {', '.join(refused)}" if refused
                else "an unknown option is refused in one line")
        if loose:
            self.report.add("warn", "bad options", f"{line}; {', '.join(loose)} take any value (no type): annotate "
                                                   "them or declare an Options model")
        else:
            self.report.add("ok", "bad options", line)

    def cache_key(self, planner: Planner, spec: str) -> None:
        cached = _cached(getattr(planner, "backend", None))
        if cached is None:
            want = "cache=true" if self.player.declares("cache") else "the response cache"
            self.report.add("warn", "cache key", f"{self.player.owner} asks its LLM without the response cache "
                                                 f"(nothing to check; with {want} a rerun is free and identical)")
            return
        declared = {k: v for k, v in self.options.items() if k != "llm"}
        info, validated = backend_options(spec, {k: v for k, v in declared.items()
                                                 if k in match_spec(spec)[0].options.model_fields})
        resolved = ResolvedBackend(cached.inner, info, validated)
        expected_plugin = resolved.cache_plugin() or {}
        if cached.options != resolved.cache_options() or cached.plugin != expected_plugin:
            self.report.add("fail", "cache key", f"{self.player.owner} does not hand the backend's declared options "
                                                 "and its plugin to the response cache (wrap_backend(…, key_options="
                                                 "resolved.cache_options(), key_plugin=resolved.cache_plugin())): "
                                                 "another option's answers would be served")
            return
        base_key = self._key(cached, resolved)
        if self._key(cached, ResolvedBackend(cached.inner, info, info.options.validated("", validated.given()))) != base_key:
            self.report.add("fail", "cache key", "the same options give two cache keys: an option's value has no stable "
                                                 "JSON form (its repr changes)")
            return
        same: list[str] = []
        varied: list[str] = []
        untried: list[str] = []
        operational = operational_fields(info.options)
        for name in info.options.model_fields:
            if name in operational:
                continue
            other = self._other(info, validated, name)
            if other is None:
                untried.append(name)
                continue
            if self._key(cached, ResolvedBackend(cached.inner, info, other)) == base_key:
                same.append(name)
            else:
                varied.append(name)
        if same:
            self.report.add("fail", "cache key", f"changing {', '.join(same)} leaves the cache key as it was: one value's "
                                                 "answers would be served for the other")
            return
        plugin = f"; the key holds {expected_plugin['name']} {expected_plugin['version']}" if expected_plugin else ""
        line = f"each declared option changes the key ({', '.join(varied)}){plugin}" if varied else \
            f"no option to vary{plugin}"
        if operational:
            line += f"; operational, not in the key: {', '.join(sorted(operational))}"
        if untried:
            self.report.add("warn", "cache key", f"{line}; no other value was found to try {', '.join(untried)} with")
        else:
            self.report.add("ok", "cache key", line)

    def _key(self, cached: CachedBackend, resolved: ResolvedBackend) -> str:
        probe = CachedBackend(cached.inner, cached.cache, resolved.cache_options(), resolved.cache_plugin())
        return probe.key(KEY_REQUEST)

    def _other(self, info: BackendInfo, validated: Options, name: str) -> Options | None:
        """The options with ``name`` set to another valid value (None: none found)."""
        current = getattr(validated, name)
        for value in _other_values(info.options, name, current, name in info.files, self.tmp):
            try:
                other = info.options.validated("", {**validated.given(), name: value})
            except (ConfigError, ValueError, TypeError):
                continue
            if getattr(other, name) != current:
                return other
        return None


def _cached(backend: Any) -> CachedBackend | None:
    """The response cache in a wrapped backend's stack (None: uncached)."""
    seen = 0
    while backend is not None and seen < 32:
        if isinstance(backend, CachedBackend):
            return backend
        backend, seen = getattr(backend, "inner", None), seen + 1
    return None


def _cut(text: str, n: int = 120) -> str:
    return text if len(text) <= n else text[: n - 3] + "..."


# ----- values to try ----------------------------------------------------------------------------------
def _literals(annotation: Any) -> list[Any]:
    origin = typing.get_origin(annotation)
    if origin is typing.Annotated:
        return _literals(typing.get_args(annotation)[0])
    if origin in (typing.Union, types.UnionType):
        return [v for a in typing.get_args(annotation) for v in _literals(a)]
    if origin is Literal:
        return list(typing.get_args(annotation))
    if isinstance(annotation, type) and issubclass(annotation, enum.Enum):
        return list(annotation)
    return []


def _bad_values(model: type[Options], name: str) -> Iterator[Any]:
    """Values option ``name`` must refuse: one of the wrong kind, and one past each bound."""
    kinds = option_kinds(model.model_fields[name].annotation)
    if kinds & {int, float} and bool not in kinds:
        yield "text"
    elif bool in kinds:
        yield "maybe"
    elif str in kinds and not _literals(model.model_fields[name].annotation):
        yield {"not": "text"}
    else:
        yield "not-one-of-them"
    for kind, bound in option_bounds(list(model.model_fields[name].metadata)).items():
        if isinstance(bound, int | float) and not isinstance(bound, bool):
            step = 1 if int in kinds and float not in kinds else max(abs(bound) * 0.5, 0.5)
            yield bound - step if kind == "ge" else bound if kind == "gt" else bound + step if kind == "le" else bound


def _other_values(model: type[Options], name: str, current: Any, is_file: bool, tmp: Path) -> Iterator[Any]:
    """Valid-looking values of option ``name`` other than ``current``, in the order to try them."""
    annotation = model.model_fields[name].annotation
    kinds = option_kinds(annotation) - {type(None)}
    for value in _literals(annotation):
        if value != current:
            yield value
    if bool in kinds:
        yield not current if isinstance(current, bool) else True
    if is_file and isinstance(current, str) and Path(current).is_file():
        copy = tmp / f"changed-{name}{Path(current).suffix}"
        copy.write_bytes(Path(current).read_bytes() + b"\n")  # other content, the same meaning
        yield str(copy)
    numbers = [v for v in (current,) if isinstance(v, int | float) and not isinstance(v, bool) and math.isfinite(v)]
    if int in kinds and float not in kinds:
        base = numbers[0] if numbers else 0
        yield from (base + 1, base - 1, base * 2, 1, 0)
    elif float in kinds:
        base = float(numbers[0]) if numbers else 0.5
        yield from (base * 2, base / 2, base + 0.1, base - 0.1, 0.5, 1.0, 0.1)
    if str in kinds and not is_file:
        yield (current + "-other") if isinstance(current, str) and current else "other"
