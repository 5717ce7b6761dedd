"""A grid's LLM spend and budget, shared by every process that plays its episodes.

The spend meter (:mod:`causalplan.llm.meter`) of each process keeps what it paid in the experiment's results
store (:class:`StoreLedger`: table ``llm_spend``), so every run and worker of the experiment on that store —
threads of the runner for HTTP endpoints, worker processes for the embedded model, Ray workers — counts the
same total against the same budget. An :class:`LLMContext` travels with each episode spec (it pickles; the
store URL inside it keeps its password, and its ``repr`` masks it) and :func:`ensure_context` installs it once
per process: the meter with the store ledger, the budget and the price table, and the endpoint rate limits
(:mod:`causalplan.llm.ratelimit`).

When the meter refuses a request (:class:`~causalplan.errors.BudgetExhausted`), the episode that asked ends
without a result: :func:`budget_stop_row` is what its worker hands back instead of a row, and the runner stops
claiming episodes, lets those in flight finish (a finished one is stored; one that needs another request ends
the same way) and returns with the reason (:attr:`~causalplan.experiments.runner.RunSummary.budget_stop`).
"""

from __future__ import annotations

import threading
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

from causalplan.errors import ConfigError
from causalplan.llm.backends.registry import match_spec
from causalplan.llm.meter import Meter, PaidRequest, Spend, install_meter
from causalplan.llm.pricing import FREE_BACKENDS, PriceTable, no_price_hint
from causalplan.llm.ratelimit import install_rates
from causalplan.planners.registry import planner_info
from causalplan.redact import redact_password
from causalplan.run_options import DEFAULT_BUDGET, DEFAULT_RATES, BudgetOptions, RateOptions

if TYPE_CHECKING:
    from causalplan.experiments.config import Experiment

#: The key of the row a worker returns for an episode the budget stopped (:func:`budget_stop_row`).
BUDGET_STOP = "budget_stop"


@dataclass(frozen=True)
class LLMContext:
    """What a process playing the grid's episodes needs to meter and pace their LLM requests (see the module docstring)."""

    store_url: str
    experiment_id: str
    budget: BudgetOptions = DEFAULT_BUDGET
    prices: PriceTable = field(default_factory=PriceTable)
    rates: RateOptions = DEFAULT_RATES

    def __repr__(self) -> str:  # never the password
        return f"LLMContext({redact_password(self.store_url)!r}, {self.experiment_id!r}, {self.budget!r})"


class StoreLedger:
    """The meter's ledger in a results store (opened on first use: an episode without an LLM never opens it)."""

    def __init__(self, store: Any, experiment_id: str):
        self._store = store if not isinstance(store, str) else None
        self._url = store if isinstance(store, str) else None
        self.experiment_id = experiment_id
        self._lock = threading.Lock()

    @property
    def store(self) -> Any:
        with self._lock:
            if self._store is None:
                from causalplan.experiments.store import Store

                assert self._url is not None
                if self._url.startswith("sqlite:///") and not Path(self._url.removeprefix("sqlite:///")).is_file():
                    raise ConfigError(f"the results store {self._url} is not on this machine: a budget shared by "
                                      "processes on several machines needs a database store (PostgreSQL)")
                self._store = Store(self._url, migrate=False)
            return self._store

    def paid(self) -> Spend:
        return self.store.spend(self.experiment_id)

    def record(self, entry: PaidRequest) -> None:
        self.store.add_spend(self.experiment_id, [entry])


_INSTALLED: LLMContext | None = None
_INSTALL_LOCK = threading.Lock()


def install_context(ctx: LLMContext, store: Any = None) -> Meter:
    """Make ``ctx`` this process's: a meter over the store ledger (``store``: an open store to use, else
    ``ctx.store_url`` is opened on first use) and the rate limits. Returns the meter."""
    global _INSTALLED
    meter = Meter(StoreLedger(store if store is not None else ctx.store_url, ctx.experiment_id), ctx.budget, ctx.prices,
                  refresh_s=0.0 if ctx.budget.limited else 1.0)
    with _INSTALL_LOCK:
        install_meter(meter)
        install_rates(ctx.rates)
        _INSTALLED = ctx
    return meter


def ensure_context(ctx: LLMContext | None) -> None:
    """Install ``ctx`` in this process unless it is the one installed (a worker's first episode of the grid)."""
    if ctx is None or ctx == _INSTALLED:
        return
    install_context(ctx)


def uninstall_context() -> None:
    """Back to no budget and the default rates (the runner, when its run ends)."""
    global _INSTALLED
    with _INSTALL_LOCK:
        install_meter(None)
        install_rates(DEFAULT_RATES)
        _INSTALLED = None


def budget_stop_row(spec_key: str, message: str, elapsed_s: float) -> dict[str, Any]:
    """The row a worker returns for an episode the budget stopped (no result: the runner stores nothing for it)."""
    return {BUDGET_STOP: message, "episode_key": spec_key, "elapsed_s": elapsed_s, "prompt_tokens": 0,
            "completion_tokens": 0, "planner_s": 0.0, "llm_s": 0.0}


@dataclass(frozen=True)
class GridLLM:
    """An LLM a grid's planners ask: its planner labels, backend and model (as the price table names models)."""

    labels: tuple[str, ...]
    backend: str
    model: str

    @property
    def free(self) -> bool:
        return self.backend in FREE_BACKENDS


def grid_llms(exp: Experiment) -> list[GridLLM]:
    """The LLMs the experiment's planners ask, from their declarations (nothing is built, no request sent)."""
    found: dict[tuple[str, str], list[str]] = {}
    for p in exp.planners:
        try:
            info = planner_info(p.name)
        except Exception:
            continue
        spec = info.llm_spec(p.options) if info.llm else None
        if spec is None:
            continue
        backend, values = match_spec(spec)
        model = str(values.get("model") or p.options.get("model") or values.get("model_path") or backend.name)
        found.setdefault((backend.name, model), []).append(p.label)
    return [GridLLM(tuple(labels), backend, model) for (backend, model), labels in found.items()]


def check_prices(exp: Experiment, budget: BudgetOptions, prices: PriceTable) -> None:
    """``--max-cost`` needs a price for every paid LLM of the grid: else one line, before any request."""
    if budget.max_cost is None:
        return
    for llm in grid_llms(exp):
        if not llm.free and prices.lookup(llm.model) is None:
            raise ConfigError(f"--max-cost {budget.max_cost:g}: {no_price_hint(llm.model)} "
                              f"(planners {', '.join(llm.labels)})")
