"""`causalplan run`: play episodes with one planner and print their traces."""

from __future__ import annotations

import sys
from pathlib import Path
from typing import Any

import typer

from causalplan.cli.application import app
from causalplan.cli.option_args import (
    DATA_DIR_HELP,
    PRICE_HELP,
    PRICES_FILE_HELP,
    backend_flag_options,
    budget_help,
    budget_of,
    parse_options,
)
from causalplan.errors import BUDGET_EXIT_STATUS, BudgetExhausted, ConfigError, plural
from causalplan.experiments.episode import provenance
from causalplan.limits import MAX_EPISODES, MAX_INT
from causalplan.llm.backends.base import DEFAULT_TEMPERATURE
from causalplan.llm.elicit import elicited_model
from causalplan.llm.meter import MemoryLedger, Meter, Spend, install_meter
from causalplan.llm.pricing import FREE_BACKENDS, no_price_hint, price_table, usd
from causalplan.objects import EXPERT, CausalModel, ObjectModel, Task, load_object
from causalplan.objects.sources import resolve_causal_model as resolve_one_causal_model
from causalplan.planners import make_planner, run_episode
from causalplan.planners.record import BeliefReplay, EpisodeRecord, Step, row_usage
from causalplan.planners.registry import plugin_distributions
from causalplan.pomdp import make_problems
from causalplan.pomdp.belief import DEFAULT_ALPHA
from causalplan.pomdp.reward import StepKind


def check_run_numbers(seed: int, runs: int, locations: int) -> None:
    """The limits of ``assist --seed`` and of a grid (docs/how-to/failure-behaviour.md): every seed used
    (``seed`` … ``seed + runs − 1``) at most 2^63 − 1, at most 10^6 episodes, checked before any is played."""
    if seed + runs - 1 > MAX_INT:
        raise ConfigError(f"--seed {seed:,} with --runs {runs:,}: the last run's seed passes {MAX_INT:,} (2^63 − 1)")
    if runs * locations > MAX_EPISODES:
        raise ConfigError(
            f"--runs {runs:,} × {locations} fault location(s) is {runs * locations:,} episodes; at most {MAX_EPISODES:,}"
        )


def resolve_causal_model(
    obj: ObjectModel, task: Task, spec: str, seed: int | None = None, data_dir: str | None = None
) -> CausalModel:
    """The one HCM a ``--causal-model`` spec names (:mod:`causalplan.objects.sources`: expert, none, crowd#K,
    aggregate, ensemble, chatgpt, llm:SPEC, FILE:LINE, an attached name; ``crowd:N`` draws from ``seed``).

    A spec naming several models (``crowd``, ``crowd:N`` with N > 1, a whole FILE) is refused with a
    message: ``run`` plays one model; the experiment grid plays each of many.
    """
    return resolve_one_causal_model(obj, task, spec, seed=seed, elicit=elicited_model, data_dir=data_dir)


class Trace:
    """The live ``causalplan run`` trace: each step printed once — an LLM step as its decision log
    (Fig. 8 style, belief replayed from the prior), any other step as one line — with the reward so far."""

    def __init__(self) -> None:
        self.total = 0
        self.replay: BeliefReplay | None = None

    def start(self, prior: dict[str, float] | None) -> None:
        self.total = 0
        self.replay = BeliefReplay(prior) if prior is not None else None

    def step(self, step: Step) -> None:
        from causalplan.planners.decision_log import format_step, has_llm_log

        self.total += step.reward
        belief = self.replay.advance(step) if self.replay is not None else None
        if has_llm_log(step):
            typer.echo(f"{format_step(step, belief)}\nreward so far {self.total}")
            return
        obs = "Success" if step.observation else "Failure"
        note = "" if step.kind == StepKind.NEW else f"  [{step.kind}: wasted step]"
        typer.echo(f"STEP {step.step:>3}  {step.action:<48} {obs:<8} reward so far {self.total:>4}{note}")


def print_summary(result: EpisodeRecord) -> None:
    status = "solved" if result.terminal else "step limit reached"
    typer.echo(
        f"{result.object} {result.task} fault={result.fault or '-'} seed={result.seed}: {status} in "
        f"{plural(result.n_steps, 'step')}; reward {result.reward} / {result.max_reward} ({result.reward_pct:.1f} %); "
        f"Basu et al. units {result.basu_reward} / {result.basu_max_reward} ({result.basu_reward_pct:.1f} %)"
    )


@app.command("run", context_settings={"allow_extra_args": True, "ignore_unknown_options": True},
             epilog="The flags an LLM backend declares are taken too (openai: --base-url URL, --reasoning-effort "
             "LEVEL; `causalplan backends` lists every backend's options).")
def run_command(
    ctx: typer.Context,
    obj_name: str = typer.Option(..., "--object", help="Catalogue name or object file."),
    task: Task = typer.Option(..., "--task", case_sensitive=False, help="assembly or troubleshooting."),
    planner_name: str = typer.Option("greedy", "--planner", help="greedy, random, oracle, llm, llm+hcm, pomcp, pomcp+hcm."),
    fault: list[str] = typer.Option([], "--fault", help="Fault location (troubleshooting), e.g. Cord-Lightbulb; repeatable."),
    all_faults: bool = typer.Option(False, "--all-faults", help="Every fault location (the default when no --fault)."),
    seed: int = typer.Option(0, "--seed", min=0, max=MAX_INT, help="Seed of the first run; run i uses seed + i."),
    runs: int = typer.Option(1, "--runs", min=1, max=MAX_EPISODES, help="Runs per fault location."),
    causal_model: str = typer.Option(EXPERT, "--causal-model", help="expert, none, crowd#K, aggregate, llm:SPEC, FILE:LINE…"),
    data_dir: str | None = typer.Option(None, "--data-dir", metavar="DIR", help=DATA_DIR_HELP),
    alpha: float | None = typer.Option(None, "--alpha", help=f"α, confidence in the causal model (default {DEFAULT_ALPHA})."),
    prior: str | None = typer.Option(None, "--prior", help="greedy: hcm or none."),
    llm: str | None = typer.Option(None, "--llm", help="LLM backend: smollm2, PATH.gguf, openai:MODEL, scripted:FILE."),
    beta: str | None = typer.Option(None, "--beta", help="β: a number, or 'logprobs'."),
    temperature: float | None = typer.Option(
        None, "--temperature", help=f"LLM sampling temperature (default {DEFAULT_TEMPERATURE})."
    ),
    no_cache: bool = typer.Option(False, "--no-cache", help="Bypass the LLM response cache."),
    simulations: int | None = typer.Option(None, "--simulations", help="POMCP simulations per step."),
    option: list[str] = typer.Option([], "--option", "-o", help="Further planner option key=value; repeatable."),
    as_json: bool = typer.Option(False, "--json", help="One JSON record per episode instead of the trace."),
    max_cost: float | None = typer.Option(None, "--max-cost", metavar="USD", help=budget_help("max_cost")),
    max_tokens: int | None = typer.Option(None, "--max-tokens", metavar="N", help=budget_help("max_tokens")),
    max_calls: int | None = typer.Option(None, "--max-calls", metavar="N", help=budget_help("max_calls")),
    price: list[str] = typer.Option([], "--price", metavar="MODEL=IN,OUT[,CACHED]", help=PRICE_HELP),
    prices_file: Path | None = typer.Option(None, "--prices", metavar="FILE", help=PRICES_FILE_HELP),
) -> None:
    """Play episodes and print the step-by-step trace and the final reward in both units."""
    backend_flags = backend_flag_options(ctx.args)  # --base-url… : flags the LLM backends declare
    obj = load_object(obj_name)
    if fault and all_faults:
        raise ConfigError("give --fault or --all-faults, not both")
    if task is Task.ASSEMBLY and fault:
        raise ConfigError("--fault is for troubleshooting; assembly has one ground truth")
    check_run_numbers(seed, runs, 1 if task is Task.ASSEMBLY else len(fault) or len(obj.faults))
    options = parse_options(option)
    options.update(backend_flags)
    flags = {
        "alpha": alpha, "prior": prior, "llm": llm, "simulations": simulations, "temperature": temperature,
        "cache": False if no_cache else None,
    }
    options.update({key: value for key, value in flags.items() if value is not None})
    if beta is not None:
        options["beta"] = beta  # a number or 'logprobs': the declaration (planners/options.py) checks it
    budget = budget_of(max_cost, max_tokens, max_calls)
    prices = price_table(price, prices_file)
    planner = make_planner(planner_name, **options)
    plugins = plugin_distributions(planner_name, options)
    _check_price(planner, budget, prices)
    hcm = resolve_causal_model(obj, task, causal_model, seed=seed, data_dir=data_dir)
    problems = make_problems(obj, task, faults=fault or None, causal_model=hcm)
    meter = Meter(MemoryLedger(), budget, prices)
    install_meter(meter)
    cached = Spend()
    try:
        for problem in problems:
            for i in range(runs):
                if as_json:
                    result = run_episode(problem, planner, seed + i)
                    print(result.model_copy(update={"provenance": provenance(plugins)}).to_json())
                else:
                    typer.echo(f"--- {problem.describe()} | planner {planner.name} | seed {seed + i}")
                    trace = Trace()
                    result = run_episode(problem, planner, seed + i, on_step=trace.step, on_start=trace.start)
                    print_summary(result)
                cached = cached + row_usage(result.to_dict())[1]
    except BudgetExhausted as exc:
        _print_spend(meter.this_process, cached)
        print(f"stopped: {exc}; the episode in play is not finished (its answers are cached: a rerun with a larger "
              "budget asks none of them again)", file=sys.stderr)
        raise typer.Exit(BUDGET_EXIT_STATUS) from None
    finally:
        install_meter(None)
    _print_spend(meter.this_process, cached)


def _check_price(planner: Any, budget: Any, prices: Any) -> None:
    """``--max-cost`` with an LLM whose price is not known: one line before any request."""
    backend = getattr(planner, "backend", None)
    if budget.max_cost is None or backend is None:
        return
    if backend.name not in FREE_BACKENDS and prices.lookup(backend.model) is None:
        raise ConfigError(f"--max-cost {budget.max_cost:g}: {no_price_hint(backend.model)}")


def _print_spend(paid: Spend, cached: Spend) -> None:
    """One line on stderr (stdout keeps the trace or the JSON records): what the LLM requests paid, and what the
    response cache served; nothing for a run without LLM tokens (no LLM, or scripted answers)."""
    if not (paid.tokens or cached.tokens or paid.cost_usd):
        return
    cost = "" if paid.unpriced and not paid.cost_usd else f", {usd(paid.cost_usd)}"
    print(f"LLM: paid {paid.tokens:,} tokens in {plural(paid.calls, 'call')}{cost}; the cache served "
          f"{cached.tokens:,} tokens in {plural(cached.calls, 'call')}", file=sys.stderr)
