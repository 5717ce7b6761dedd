"""The compiled POMCP plays exactly the golden traces (tests/golden/pomcp_traces.json, recorded before its
speed-ups): the same actions, observations, rewards, values, visits, particles and nodes, step by step."""

from __future__ import annotations

import json

import pytest

from pomcp_golden import CASES, GOLDEN, case_id, traces

GOLDEN_TRACES = json.loads(GOLDEN.read_text())


def test_every_case_has_its_golden_traces():
    assert sorted(GOLDEN_TRACES) == sorted(case_id(c) for c in CASES)
    # the cases reach the random finish (particles ran out) and long bicycle episodes
    flat = [s for eps in GOLDEN_TRACES.values() for e in eps for s in e["steps"]]
    assert any(s[3]["random"] for s in flat)
    assert max(len(e["steps"]) for e in GOLDEN_TRACES[case_id(CASES[1])]) > 10


@pytest.mark.parametrize("case", CASES, ids=case_id)
def test_the_search_plays_the_golden_traces(case):
    assert traces(case) == GOLDEN_TRACES[case_id(case)]
