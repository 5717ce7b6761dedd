"""An LLM-backend plugin for causalplan: answers read from a table instead of a model.

The table is a CSV file with the columns ``step,action,parts`` (parts joined by ``;``): the answer to
an episode's step i is row i's action (the last row's after the table ends), as the answer JSON the
LLM planners parse. Each answer carries one token log-probability, log(``confidence``), so with
``beta: logprobs`` the planner's β is the option ``confidence``.

Installed (``pip install -e examples/plugins/causalplan-table``), it is the backend ``table``:
``causalplan backends table``, ``causalplan run --planner llm+hcm --llm table:answers.csv -o
confidence=0.8 --beta logprobs``. See docs/plugins.md.
"""

from __future__ import annotations

import csv
import json
import math
from pathlib import Path

from pydantic import Field, field_validator

from causalplan.llm.backends.base import Backend, LLMRequest, LLMResponse
from causalplan.llm.backends.registry import BackendInfo, SpecForm
from causalplan.options import Options


def read_table(path: str) -> list[tuple[str, list[str]]]:
    """The rows of a table file: (action, parts), in step order."""
    with open(path, encoding="utf-8", newline="") as f:
        rows = sorted(csv.DictReader(f), key=lambda r: int(r["step"]))
    return [(r["action"].strip(), [p.strip() for p in r["parts"].split(";") if p.strip()]) for r in rows]


class TableOptions(Options):
    """The backend's options: every one that is not operational keys the response cache."""

    file: str = Field(min_length=1, description="The table (set by table:FILE): a CSV file with step,action,parts.")
    confidence: float = Field(0.9, gt=0.0, le=1.0, description="The probability each answer claims (β with beta: logprobs).")

    @field_validator("file")
    @classmethod
    def _readable(cls, v: str) -> str:
        if not Path(v).is_file():
            raise ValueError(f"no such file {v}")
        try:
            if not read_table(v):
                raise ValueError("the table has no rows")
        except (KeyError, ValueError, csv.Error) as exc:
            raise ValueError(f"not a table of step,action,parts ({exc})") from None
        return v


class TableBackend(Backend):
    """Subclassing Backend gives every member of the LLMBackend protocol a default; this one writes
    ``generate`` only (free answers, the default answer limit, no scoring: Backend's Capabilities())."""

    name = "table"

    def __init__(self, file: str, confidence: float):
        self.model = Path(file).name
        self.rows = read_table(file)
        self.confidence = confidence

    def generate(self, request: LLMRequest) -> LLMResponse:
        action, parts = self.rows[min(request.step, len(self.rows) - 1)]
        text = json.dumps({"reasoning": "from the table", "next_step": {"action": action, "parts": parts}})
        logprobs = (math.log(self.confidence),) if request.settings.logprobs else None
        return LLMResponse(text=text, model=self.model, token_logprobs=logprobs, finish_reason="stop")


#: What the entry point names: the spec forms it answers to, its options, its factory.
BACKEND = BackendInfo(
    name="table",
    description="Answers read from a CSV table, one row per step, claiming a fixed confidence (a plugin).",
    forms=(SpecForm("table:FILE", r"table:(?P<file>.+)"),),
    options=TableOptions,
    factory="causalplan_table:TableBackend",
    files=("file",),  # an option naming a file: resolved against a config's folder, keyed by its content
)
