"""A backend built only to plan (``experiment plan``) needs no API key and cannot send anything."""

from __future__ import annotations

import pytest

from causalplan.errors import BackendError
from causalplan.llm.backends.base import LLMRequest, Message, is_planning_only, planning_only
from causalplan.llm.backends.openai_compat import OpenAICompatBackend


def test_no_key_is_needed_to_plan_and_nothing_can_be_sent(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.delenv("OPENAI_API_KEY", raising=False)
    monkeypatch.delenv("OPENAI_BASE_URL", raising=False)
    with pytest.raises(BackendError, match="no API key"):
        OpenAICompatBackend("gpt-4o")
    with planning_only():
        assert is_planning_only()
        backend = OpenAICompatBackend("gpt-4o")
    assert not is_planning_only()
    assert backend.endpoint == "https://api.openai.com:443/v1"  # what the response cache keys on, as a run's
    with pytest.raises(BackendError, match="built only to plan"):
        backend.generate(LLMRequest(messages=(Message(role="user", content="hi"),)))
