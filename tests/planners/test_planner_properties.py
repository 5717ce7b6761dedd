"""Laws every planner obeys on any object: random object files, both tasks.

For random objects (3–7 parts, random ground truth and causal models) written as YAML and loaded
with ``load_object``, every planner that needs no model — greedy on both priors, random, oracle,
POMCP with and without the HCM prior (few simulations), and ``llm`` / ``llm+hcm`` through a
scripted backend answering at random — ends its episode within the step limit; its paper reward
lies between the step limit's (−A) and the oracle's; the two reward units give the same step
count; and a planner with a factored belief keeps it in [0, 1].
"""

from __future__ import annotations

import itertools
import json
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import yaml
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from causalplan import load_object, make_planner, run_episode
from causalplan.llm import ScriptedBackend
from causalplan.pomdp import assembly_problem, troubleshooting_problem
from causalplan.pomdp.belief import FactoredBelief
from causalplan.pomdp.problem import Problem

pytest.importorskip("numba", reason="the POMCP planners need numba")

NAMES = ["Base", "Cord", "Lightbulb", "Shade", "Pull_chain", "Frame", "Wheel", "Chain", "Valve", "Tank", "Lamp_body"]
FUNCTIONS = ["Hold it together", "Carry electricity", "Generate light", "Let water through", "Turn: the wheel"]
SIMULATIONS = 64


@st.composite
def object_files(draw) -> dict[str, Any]:
    """The content of a valid object file: 3–7 parts, random truth and expert causal models."""
    parts = draw(st.lists(st.sampled_from(NAMES), min_size=3, max_size=7, unique=True))
    pairs = [list(p) for p in itertools.combinations(parts, 2)]
    attributes: list[str | list[str]] = [*pairs, *parts]  # a lone name is the part itself

    def subset(items: Sequence) -> list:
        return draw(st.lists(st.sampled_from(items), min_size=1, max_size=len(items), unique_by=str))

    return {
        "name": "random_object",
        "function": draw(st.sampled_from(FUNCTIONS)),
        "parts": {p: {"function": draw(st.sampled_from(FUNCTIONS)), "aliases": [p.lower().replace("_", "")]}
                  for p in parts},
        "assembly": {"connections": subset(pairs), "causal_model": subset(pairs)},
        "troubleshooting": {"problem": "It does not work", "faults": subset(attributes), "causal_model": subset(attributes)},
    }


def answers(problem: Problem) -> st.SearchStrategy[list[str]]:
    """Enough random answers for an episode: actions of the task (often repeated), a part the
    object does not have, the other task's verb, or no answer at all."""
    def answer(verb: str, parts: Sequence[str]) -> str:
        return json.dumps({"reasoning": "r", "next_step": {"action": verb, "parts": list(parts)}})

    other_verb = "Replace" if problem.verbs == ("Connect",) else "Connect"
    one = st.one_of(
        st.sampled_from(problem.actions).map(lambda a: answer(a.verb, a.parts)),
        st.sampled_from(problem.actions[:3]).map(lambda a: answer(a.verb, a.parts)),
        st.just(answer(problem.verbs[0], ["Socket"])),
        st.sampled_from(problem.object.pairs).map(lambda a: answer(other_verb, a.parts)),
        st.sampled_from(["", "I do not know.", "{", '{"next_step": null}']),
    )
    return st.lists(one, min_size=problem.step_limit, max_size=problem.step_limit)


class Probe:
    """Wraps a planner; after every decision and observation checks its policy's belief, if it has one."""

    def __init__(self, planner: Any):
        self.planner = planner
        self.name = planner.name
        self.beliefs_seen = 0

    def settings(self) -> dict[str, Any]:
        return self.planner.settings()

    def start(self, problem: Problem, rng: np.random.Generator) -> ProbePolicy:
        return ProbePolicy(self, self.planner.start(problem, rng))


class ProbePolicy:
    def __init__(self, probe: Probe, policy: Any):
        self.probe, self.policy = probe, policy
        self.check()

    @property
    def belief(self) -> FactoredBelief | None:  # the episode record reads B_0 from here
        return getattr(self.policy, "belief", None)

    def check(self) -> None:
        if self.belief is not None:
            values = list(self.belief.as_dict().values())
            assert all(0.0 <= p <= 1.0 for p in values), values
            self.probe.beliefs_seen += 1

    def decide(self, history: Any) -> Any:
        decision = self.policy.decide(history)
        self.check()
        return decision

    def observe(self, decision: Any, outcome: Any) -> None:
        self.policy.observe(decision, outcome)
        self.check()


def planners(problem: Problem, draw: Any) -> dict[str, Any]:
    return {
        "greedy+hcm": make_planner("greedy"),
        "greedy": make_planner("greedy", prior="none"),
        "random": make_planner("random"),
        "pomcp": make_planner("pomcp", simulations=SIMULATIONS),
        "pomcp+hcm": make_planner("pomcp+hcm", simulations=SIMULATIONS),
        "llm": make_planner("llm", llm=ScriptedBackend(draw(answers(problem)))),
        "llm+hcm": make_planner("llm+hcm", llm=ScriptedBackend(draw(answers(problem)))),
    }


@settings(max_examples=50, deadline=None, suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large])
@given(spec=object_files(), data=st.data(), seed=st.integers(0, 2**32 - 1))
def test_every_planner_obeys_the_episode_laws_on_random_objects(tmp_path_factory, spec, data, seed) -> None:
    path: Path = tmp_path_factory.mktemp("objects") / "random_object.yaml"
    path.write_text(yaml.safe_dump(spec, sort_keys=False), encoding="utf-8")
    obj = load_object(path)
    assert obj.n_parts == len(spec["parts"])
    fault = data.draw(st.sampled_from([f.label for f in obj.faults]), label="fault")
    for problem in (assembly_problem(obj), troubleshooting_problem(obj, fault)):
        a = problem.n_actions
        oracle = run_episode(problem, make_planner("oracle"), seed=seed)
        assert oracle.terminal and oracle.reward == problem.max_reward and oracle.basu_reward == problem.basu_max_reward
        for label, planner in planners(problem, data.draw).items():
            probe = Probe(planner)
            record = run_episode(problem, probe, seed=seed)
            s, solved = record.n_steps, record.terminal
            where = f"{label} on {problem.describe()}"
            assert 1 <= s <= problem.step_limit and (solved or s == problem.step_limit), where
            assert -a <= record.reward <= oracle.reward, where
            # the step count read back from each unit: paper (P + n) - (s - 1) or -s;
            # Basu et al. -s, -9 more per repeat, +A if solved
            repeats = sum(step.kind == "repeat" for step in record.steps)
            assert (problem.terminal_bonus + 1 - record.reward if solved else -record.reward) == s, where
            assert -(record.basu_reward - (a if solved else 0) + 9 * repeats) == s, where
            if label in ("greedy+hcm", "greedy", "llm+hcm"):
                assert probe.beliefs_seen == 1 + 2 * s, where  # checked at start and after each decide/observe
