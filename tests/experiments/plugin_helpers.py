"""A planner registered at run time by the plugin tests (importable by spawned workers: this folder is on
sys.path, which spawned workers inherit)."""

from __future__ import annotations

from typing import Any

from pydantic import Field

from causalplan.options import Options
from causalplan.planners.random_planner import RandomPlanner


class MineOptions(Options):
    label: str = Field("mine", description="A word stored in the settings.")


class MinePlanner(RandomPlanner):
    """Random play under another name."""

    def __init__(self, **options: Any) -> None:
        super().__init__(name="mine")
        self.word = MineOptions.validated("planner mine", options).label

    def settings(self) -> dict[str, Any]:
        return {"label": self.word}


class EchoOptions(Options):
    word: str = Field(description="What the backend answers (set by echo:WORD).")


class EchoBackend:
    """An LLM backend that always gives the same answer."""

    name = "echo"

    def __init__(self, word: str) -> None:
        self.model = word

    def generate(self, request: Any) -> Any:
        from causalplan.llm.backends.base import LLMResponse

        return LLMResponse(text=self.model, model=self.model)
