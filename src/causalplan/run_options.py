"""How a run does its work: the run's operational options, declared once.

This module imports only the options base (the CLI reads it when it starts). None of them changes what an
episode computes (they are :data:`~causalplan.options.OPERATIONAL`): a run
stopped by one resumes on the same store with another value. ``causalplan experiment run`` makes a flag
of each (``--episode-retries``), its default and help taken from here.
"""

from __future__ import annotations

from pydantic import Field

from causalplan.options import OPERATIONAL, Options


class RunOptions(Options):
    """The operational options of ``experiment run`` (see the module docstring)."""

    episode_retries: int = Field(
        2, ge=0, le=100,
        description="Times an episode is played again when its worker process crashed or its node was lost "
        "(Ray executor: each time after a longer wait); an episode that still fails is reported at the end and the "
        "rest of the grid is played.",
        json_schema_extra={OPERATIONAL: True},
    )


#: The defaults, for callers that set none.
DEFAULT_RUN_OPTIONS = RunOptions.model_validate({})


class BudgetOptions(Options):
    """What an experiment's LLM requests may spend, in all (``--max-cost``, ``--max-tokens``, ``--max-calls``): the
    requests paid so far by every run of the experiment on its store, plus this run's requests in flight. A request
    that would pass a limit is not sent; the run stops cleanly (exit status 3) and a rerun with a larger budget
    resumes. Answers from the response cache are free and count against nothing."""

    max_cost: float | None = Field(
        None, ge=0, description="USD the experiment's LLM requests may cost in all (prices: --price, the shipped table).",
        json_schema_extra={OPERATIONAL: True},
    )
    max_tokens: int | None = Field(
        None, ge=0, description="Tokens (prompt + completion, reasoning included) the experiment's LLM requests may use in all.",
        json_schema_extra={OPERATIONAL: True},
    )
    max_calls: int | None = Field(
        None, ge=0, description="LLM requests the experiment may send in all (answers from the cache are free).",
        json_schema_extra={OPERATIONAL: True},
    )

    @property
    def limited(self) -> bool:
        return any(v is not None for v in (self.max_cost, self.max_tokens, self.max_calls))


class RateOptions(Options):
    """How hard one run presses an HTTP LLM endpoint (per endpoint, per process)."""

    llm_concurrency: int = Field(
        4, ge=1, le=1024,
        description="HTTP requests in flight per LLM endpoint at most (halved on a 429, grown back by one after a run "
        "of answers).", json_schema_extra={OPERATIONAL: True},
    )
    rpm: float | None = Field(
        None, gt=0, description="Requests per minute per LLM endpoint at most.", json_schema_extra={OPERATIONAL: True},
    )
    tpm: int | None = Field(
        None, gt=0, description="Tokens per minute per LLM endpoint at most (prompt + expected completion, counted "
        "before each request).", json_schema_extra={OPERATIONAL: True},
    )


DEFAULT_BUDGET = BudgetOptions.model_validate({})
DEFAULT_RATES = RateOptions.model_validate({})
