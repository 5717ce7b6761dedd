"""``mask: tried`` and ``policy: score`` (p_LLM over every untried action; ``selection: product``)."""

from __future__ import annotations

import json
import math

import pytest

from causalplan import load_object, make_planner, run_episode, troubleshooting_problem
from causalplan.errors import ConfigError
from causalplan.llm import ScriptedBackend
from causalplan.llm.sampling import CandidateScores


def answer(action: str, *parts: str) -> str:
    return json.dumps({"reasoning": "r", "next_step": {"action": action, "parts": list(parts)}})


@pytest.fixture(scope="module")
def lamp():
    return troubleshooting_problem(load_object("wall_lamp"), "Lightbulb")


class FakeScorer:
    """A backend that scores candidates: log-likelihood ``prefs[action text]`` (default −10)."""

    name = "fake-scorer"
    model = "fake"

    def __init__(self, prefs: dict[str, float]):
        self.prefs = prefs
        self.calls: list[list[str]] = []

    def generate(self, request):  # pragma: no cover - policy score never samples
        raise AssertionError("policy score must not sample")

    def score_candidates(self, messages, texts):
        self.calls.append(list(texts))
        names = []
        for t in texts:
            step = json.loads(t)["next_step"]
            names.append(f"{step['action']}({', '.join(step['parts'])})")
        return CandidateScores(tuple(self.prefs.get(n, -10.0) for n in names), prompt_tokens=100, evaluated_tokens=150)


def test_mask_tried_lists_only_untried_actions(lamp):
    backend = ScriptedBackend([answer("Replace", "Cord"), answer("Replace", "Cord"), answer("Replace", "Lightbulb")])
    result = run_episode(lamp, make_planner("llm", llm=backend, mask="tried", constrained=True), seed=0)
    assert [s.info.llm.failure for s in result.steps] == ["ok-new", "repeat", "ok-new"]  # the parse still rejects a tried one
    second = backend.requests[1]
    listed = second.messages[1].content.rsplit("Actions not tried yet (suggest one of these): ", 1)[1]
    assert "Replace(Cord)" not in listed.split("; ") and "Replace(Lightbulb)" in listed.split("; ")
    assert len(listed.split("; ")) == len(lamp.attributes) - 1
    schema = json.dumps(second.settings.response_schema)
    assert '["Cord"]' not in schema and '["Lightbulb"]' in schema
    assert '["Cord"]' in json.dumps(backend.requests[0].settings.response_schema)


def test_the_default_prompt_lists_nothing(lamp):
    backend = ScriptedBackend([answer("Replace", "Lightbulb")])
    run_episode(lamp, make_planner("llm", llm=backend), seed=0)
    assert "Actions not tried yet" not in backend.requests[0].messages[1].content


def test_policy_score_acts_on_argmax_p(lamp):
    scorer = FakeScorer({"Replace(Cord)": -1.0, "Replace(Lightbulb)": -2.0})
    result = run_episode(lamp, make_planner("llm", llm=scorer, policy="score", cache=False), seed=0)
    assert [s.action for s in result.steps] == ["Replace(Cord)", "Replace(Lightbulb)"] and result.terminal
    dist = result.steps[0].info.distribution
    assert len(dist) == len(lamp.attributes) and sum(dist.values()) == pytest.approx(1.0, abs=1e-4)
    assert dist["Replace(Cord)"] == pytest.approx(math.e / (math.e + 1 + 8 * math.exp(-8)), abs=1e-5)
    assert len(scorer.calls[1]) == len(lamp.attributes) - 1  # tried actions are not candidates
    assert result.steps[0].info.llm.failure == "ok-new" and result.prompt_tokens == 200


def test_product_weighs_p_by_the_belief(lamp):
    # p_LLM favours Lamp_body-Lightbulb (not in the HCM: B = 0.1); Cord is in it (B = 0.9)
    prefs = {"Inspect_and_correct_if_necessary(Lamp_body, Lightbulb)": 0.0, "Replace(Cord)": -1.0, "Replace(Lightbulb)": -1.5}
    scorer = FakeScorer(prefs)
    planner = make_planner("llm+hcm", llm=scorer, policy="score", selection="product", alpha=0.9, cache=False)
    step = run_episode(lamp, planner, seed=0).steps[0]
    # B·p: 0.1·1 vs 0.9·e^-1 = 0.33 vs 0.9·e^-1.5 = 0.2 → Replace(Cord), overriding p's argmax
    assert step.action == "Replace(Cord)" and step.info.case == 2 and step.info.llm.failure == "ok-but-overridden"
    assert step.info.update is None and step.info.selection == "product"
    # τ = 0: p^0 = 1, greedy on B (first of the 0.9 attributes in attribute order)
    flat = make_planner("llm+hcm", llm=FakeScorer(prefs), policy="score", selection="product", tau=0, alpha=0.9,
                        cache=False, tie_break="first")
    assert run_episode(lamp, flat, seed=0).steps[0].action == "Inspect_and_correct_if_necessary(Lightbulb, Cord)"


def test_policy_score_needs_a_scoring_backend():
    with pytest.raises(ConfigError, match="policy=score"):
        make_planner("llm", llm=ScriptedBackend([]), policy="score")
    with pytest.raises(ConfigError, match="selection=product"):
        make_planner("llm", llm=FakeScorer({}), policy="score", selection="product", cache=False)


@pytest.mark.slow
def test_embedded_scores_are_the_same_with_and_without_the_kv_cache():
    pytest.importorskip("llama_cpp")
    from causalplan.llm.backends.embedded import EmbeddedBackend, default_model_path
    from causalplan.llm.prompts import HistoryEntry, build_messages
    from causalplan.llm.sampling import candidate_text

    if not default_model_path().is_file():
        pytest.skip("no SmolLM2 model file")
    problem = troubleshooting_problem(load_object("wall_lamp"), "Lightbulb")
    backend = EmbeddedBackend(n_ctx=2048)
    texts = [candidate_text(problem.action_for(a).verb, a.parts) for a in problem.attributes]
    messages = build_messages(problem.object, problem.task, [], "none")
    first = backend.score_candidates(messages, texts)
    other = build_messages(problem.object, problem.task, [HistoryEntry("Replace(Cord)", False)], "none")
    backend.score_candidates(other, texts)  # one more history step
    again = backend.score_candidates(messages, texts)  # the shared prefix comes from the KV cache
    assert len(first.logliks) == len(texts) and all(math.isfinite(x) and x < 0 for x in first.logliks)
    assert again.cached_prompt_tokens > 500 and again.evaluated_tokens < first.evaluated_tokens
    # equal up to llama.cpp's numerics (the prompt read in other batches and cells; ~0.3 measured, llm/backends/_batch.py
    # notes up to ~0.6); a stale or misplaced KV cache is off by nats
    assert again.logliks == pytest.approx(first.logliks, abs=0.6)


@pytest.mark.slow
def test_embedded_trie_scores_match_one_candidate_at_a_time():
    """Candidates sharing prefixes are scored as a trie (one batch entry per shared token, carrying every
    sharing candidate's sequence id): each score must match scoring that candidate alone (a single path)."""
    pytest.importorskip("llama_cpp")
    from causalplan.llm.backends import _score
    from causalplan.llm.backends.embedded import EmbeddedBackend, chat_tokens, default_model_path, get_llama
    from causalplan.llm.prompts import build_messages
    from causalplan.llm.sampling import candidate_text

    if not default_model_path().is_file():
        pytest.skip("no SmolLM2 model file")
    problem = troubleshooting_problem(load_object("wall_lamp"), "Lightbulb")
    backend = EmbeddedBackend(n_ctx=2048)
    llama = get_llama(backend.path, 256, backend.n_threads, False)
    prompt, _ = chat_tokens(llama, [m.model_dump() for m in build_messages(problem.object, problem.task, [], "none")])
    texts = [candidate_text(problem.action_for(a).verb, a.parts) for a in problem.attributes]
    cands = [list(llama.tokenize(t.encode(), add_bos=False, special=False)) for t in texts]
    together, _, _, _ = _score.score(llama, prompt, cands, backend.n_threads)
    _, _, decoded, _ = _score.score(llama, prompt, cands, backend.n_threads)  # the prompt cached: only the trie
    alone = [_score.score(llama, prompt, [c], backend.n_threads)[0][0] for c in cands]
    assert decoded < sum(len(c) + 1 for c in cands) / 2  # the shared prefixes are evaluated once
    # equal up to llama.cpp's batch numerics (≤ 0.35 seen here, ~0.6 documented); a candidate that saw
    # another's tokens, or a token scored at the wrong node, is off by nats
    assert together == pytest.approx(alone, abs=0.7)


def test_embedded_scoring_refuses_a_prompt_past_n_ctx():
    """A prompt and candidate longer than the backend's ``n_ctx`` is an error naming n_ctx, as on the
    sequential path; before, scoring made itself a larger context and scored past the model's window."""
    pytest.importorskip("llama_cpp")
    from causalplan.errors import BackendError
    from causalplan.llm.backends.embedded import EmbeddedBackend, default_model_path
    from causalplan.llm.prompts import build_messages

    if not default_model_path().is_file():
        pytest.skip("no SmolLM2 model file")
    problem = troubleshooting_problem(load_object("wall_lamp"), "Lightbulb")
    messages = build_messages(problem.object, problem.task, [], "none")
    with pytest.raises(BackendError, match=r"more than n_ctx \(256\); pass a larger n_ctx"):
        EmbeddedBackend(n_ctx=256).score_candidates(messages, ['{"next_step": {"action": "Replace"}}'])


def test_scoring_contexts_are_never_used_or_closed_by_two_threads_at_once(monkeypatch):
    """Threads (an assistant's sessions, a planner used from threads) share one scoring context per model;
    a call that needs a larger context closes the old one. A fake context records what overlaps: nothing may."""
    import threading
    import time

    from causalplan.llm.backends import _score

    active, seen, closed_in_use = [0], [0], []
    guard = threading.Lock()

    class Context:
        def __init__(self, llama, *, n_threads, n_ctx, n_seq, n_batch=512):
            self.n_ctx, self.n_seq, self.busy = n_ctx, n_seq, False

        def fits(self, prompt, cands):
            return _score._cells(prompt, cands) <= self.n_ctx

        def close(self):
            if self.busy:
                closed_in_use.append(self)

        def score(self, prompt, cands):
            with guard:
                active[0] += 1
                seen[0] = max(seen[0], active[0])
            self.busy = True
            time.sleep(0.01)
            self.busy = False
            with guard:
                active[0] -= 1
            return [-1.0] * len(cands), 0, len(prompt)

    monkeypatch.setattr(_score, "ScoreContext", Context)
    monkeypatch.setattr(_score, "_CONTEXTS", {})
    llama = object()

    def worker(i: int) -> None:
        for j in range(10):  # growing prompts: some calls rebuild the shared context
            assert _score.score(llama, [1] * (1000 + 700 * ((i + j) % 5)), [[2, 3]] * 3, 1)[0] == [-1.0] * 3

    threads = [threading.Thread(target=worker, args=(i,)) for i in range(4)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert seen[0] == 1 and not closed_in_use
