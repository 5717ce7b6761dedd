"""An LLM grid against an API-like server: throughput, requests paid twice, the budget's overshoot.

The server is the fault-injecting fake of the tests (``tests/llm/fake_server.py``, on 127.0.0.1): each answer
takes a uniform 1–2 s, at most 16 requests are served at once (more get HTTP 429), and a fraction of the others
(``--p429``, 20 % by default) is refused with HTTP 429 at random, each 429 with ``Retry-After`` (``--retry-after``
seconds). The grid: the wall lamp and the flashlight, both tasks, ``llm`` and ``llm+hcm`` (whose first requests of
a cell are identical), ``--runs`` runs, played through the real runner, store, cache and backend stack, with
``--llm-concurrency`` requests in flight per endpoint (the limit; 16 by default).

Printed: requests sent, answered, refused (429), requests/s and answered/s over the run, byte-identical requests
answered twice (the target is 0), the endpoint's peak in flight, and the plan's estimate (``causalplan experiment
plan``, where installed) against the calls, tokens and cost the run paid; then, with ``--budget-fraction F``, a
run on fresh caches under ``--max-cost`` = F × the first run's cost: spent, budget, overshoot and the requests in
flight when it stopped.

    .venv/bin/python benchmarks/api_study.py [--runs 3] [--p429 0.2] [--retry-after 1] [--llm-concurrency 16]
                                            [--budget-fraction 0.5] [--json]
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import yaml

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tests" / "llm"))

from fake_server import FakeServer  # noqa: E402

from causalplan.experiments import Store, load_config, run_experiment  # noqa: E402
from causalplan.experiments.config import LLMOverride  # noqa: E402
from causalplan.llm.pricing import Price, PriceTable  # noqa: E402
from causalplan.run_options import BudgetOptions, RateOptions  # noqa: E402

#: A price for the fake model (USD per 1M tokens, like gpt-4o's), so that cost and budget have numbers.
FAKE_PRICE = Price(2.5, 10.0, 1.25)


def answers() -> list[str]:
    """Every action of the grid's objects as an answer (the fake picks one per request by its messages' hash)."""
    from causalplan.objects import load_object
    from causalplan.pomdp import make_problems

    out = []
    for name in ("wall_lamp", "flashlight"):
        obj = load_object(name)
        for task in ("assembly", "troubleshooting"):
            problem = make_problems(obj, task)[0]
            for att in problem.attributes:
                action = problem.action_for(att)
                out.append(json.dumps({"reasoning": "a likely cause given the parts",
                                       "next_step": {"action": action.verb, "parts": list(att.parts)}}))
    return out


def write_config(folder: Path, runs: int) -> Path:
    path = folder / "api_study.yaml"
    path.write_text(yaml.safe_dump({
        "name": "api_study", "objects": ["wall_lamp", "flashlight"], "tasks": ["assembly", "troubleshooting"],
        "planners": [{"name": "llm"}, {"name": "llm+hcm"}], "runs": runs, "seed": 2025, "faults": 3,
    }))
    return path


def play(config: Path, url: str, folder: Path, rates: RateOptions, budget: BudgetOptions) -> dict[str, Any]:
    os.environ["CAUSALPLAN_CACHE_DIR"] = str(folder / "cache")
    exp = load_config(config, llm=LLMOverride("openai:fake-api", {"base_url": url, "temperature": 0.7}))
    prices = PriceTable().with_prices({"fake-api": FAKE_PRICE})
    store = Store(folder / "results.sqlite")
    plan = _plan(exp, store, prices)
    t0 = time.perf_counter()
    summary = run_experiment(exp, store, progress=False, rates=rates, budget=budget, prices=prices, workers=1)
    wall = time.perf_counter() - t0
    return {"summary": summary, "wall_s": wall, "plan": plan, "keys": store.spend_keys(exp.name)}


def _plan(exp: Any, store: Any, prices: PriceTable) -> dict[str, Any] | None:
    try:
        from causalplan.experiments.plan import plan_experiment  # type: ignore[import-not-found,unused-ignore]
    except ImportError:
        return None
    try:
        result: dict[str, Any] = plan_experiment(exp, store=store, prices=prices).to_json()
        return result
    except Exception as exc:  # the plan is a figure beside the run, not the run
        return {"error": f"{type(exc).__name__}: {exc}"}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--runs", type=int, default=3)
    ap.add_argument("--p429", type=float, default=0.2)
    ap.add_argument("--retry-after", default="1", help="the 429's Retry-After, seconds (or an HTTP date)")
    ap.add_argument("--retry-after-ms", default=None, help="send retry-after-ms instead")
    ap.add_argument("--max-concurrent", type=int, default=16, help="requests the server serves at once")
    ap.add_argument("--llm-concurrency", type=int, default=16)
    ap.add_argument("--budget-fraction", type=float, default=0.5, help="0: no budget run")
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args()

    out: dict[str, Any] = {"settings": vars(args)}
    with tempfile.TemporaryDirectory(prefix="api-study-") as tmp:
        folder = Path(tmp)
        config = write_config(folder, args.runs)
        rates = RateOptions(llm_concurrency=args.llm_concurrency, rpm=None, tpm=None)
        srv = FakeServer("ok", latency_s=(1.0, 2.0), max_concurrent=args.max_concurrent, p_429=args.p429,
                         retry_after=args.retry_after, retry_after_ms=args.retry_after_ms, answers=answers(),
                         lifetime_s=3600, max_requests=10**7, seed=1, realistic_usage=True).start()
        try:
            run = play(config, srv.url, folder / "run", rates, BudgetOptions())
            s = run["summary"]
            answered = sum(srv.answered.values())
            sent = srv.chat_calls
            out["run"] = {
                "episodes": s.played, "wall_s": round(run["wall_s"], 1), "requests_sent": sent, "answered": answered,
                "refused_429": srv.refused_429, "requests_per_s": round(sent / run["wall_s"], 2),
                "answered_per_s": round(answered / run["wall_s"], 2), "duplicates_answered": srv.duplicates,
                "paid_twice_in_ledger": sum(n - 1 for n in run["keys"].values()),
                "peak_in_flight_at_server": srv.peak_concurrent, "paid_calls": s.paid.calls,
                "paid_tokens": s.paid.tokens, "paid_cost_usd": round(s.paid.cost_usd, 6),
                "cache_served_calls": s.cached_calls,
            }
            out["plan"] = run["plan"]
        finally:
            srv.stop()
        if args.budget_fraction > 0:
            cost = out["run"]["paid_cost_usd"]
            budget = BudgetOptions(max_cost=args.budget_fraction * cost, max_tokens=None, max_calls=None)
            srv = FakeServer("ok", latency_s=(1.0, 2.0), max_concurrent=args.max_concurrent, p_429=args.p429,
                             retry_after=args.retry_after, retry_after_ms=args.retry_after_ms, answers=answers(),
                             lifetime_s=3600, max_requests=10**7, seed=2, realistic_usage=True).start()
            try:
                run = play(config, srv.url, folder / "budget", rates, budget)
            finally:
                srv.stop()
            s = run["summary"]
            spent = s.spend_total.cost_usd
            out["budget"] = {"budget_usd": round(budget.max_cost or 0, 6), "spent_usd": round(spent, 6),
                             "overshoot_usd": round(max(0.0, spent - (budget.max_cost or 0)), 6),
                             "overshoot_calls_at_mean": round(max(0.0, spent - (budget.max_cost or 0))
                                                              / max(spent / max(s.spend_total.calls, 1), 1e-12), 2),
                             "stopped": s.budget_stop, "episodes_stored": s.played}
    if args.json:
        print(json.dumps(out, indent=1, default=str))
        return
    r = out["run"]
    print(f"fake API: 1-2 s a call, {args.max_concurrent} at once, {100 * args.p429:.0f} % 429 (Retry-After "
          f"{args.retry_after_ms + ' ms' if args.retry_after_ms else args.retry_after + ' s'}); --llm-concurrency "
          f"{args.llm_concurrency}")
    print(f"run: {r['episodes']} episodes in {r['wall_s']} s; {r['requests_sent']} requests sent, {r['answered']} answered, "
          f"{r['refused_429']} refused (429)")
    print(f"  requests/s {r['requests_per_s']}, answered/s {r['answered_per_s']}; byte-identical requests answered twice: "
          f"{r['duplicates_answered']} (ledger: {r['paid_twice_in_ledger']}); peak in flight at the server "
          f"{r['peak_in_flight_at_server']}")
    print(f"  paid {r['paid_calls']} calls, {r['paid_tokens']:,} tokens, ${r['paid_cost_usd']:.4f}; the cache served "
          f"{r['cache_served_calls']} calls")
    plan = out.get("plan")
    total = plan.get("total") if isinstance(plan, dict) else None
    if not isinstance(total, dict):
        print(f"plan: not available ({plan})")
    else:
        tokens = total["prompt_tokens_paid_expected"] + total["completion_tokens_paid_expected"]
        print(f"plan (before the run): calls {total['calls_paid_expected']:,} expected, {total['calls_paid_worst']:,} at most "
              f"(paid: {r['paid_calls']:,}); tokens {tokens:,} "
              f"expected (paid: {r['paid_tokens']:,}); USD {total['cost_usd_expected']:.4f} expected, "
              f"{total['cost_usd_worst']:.4f} at most (paid: {r['paid_cost_usd']:.4f})")
    if "budget" in out:
        b = out["budget"]
        print(f"budget run: ${b['spent_usd']:.4f} spent of ${b['budget_usd']:.4f} (overshoot ${b['overshoot_usd']:.4f}, "
              f"{b['overshoot_calls_at_mean']} calls at the mean cost); {b['episodes_stored']} episodes stored; "
              f"{b['stopped']}")


if __name__ == "__main__":
    main()
