"""The plan (``causalplan experiment plan``) of the paper's grid for each of the paper's models at the shipped prices,
and how long each plan takes: the figures docs/api-study.md quotes. Nothing is sent (no key is needed); the response
cache is an empty temporary folder unless ``--cache-dir`` names one, and no store is read unless ``--store`` is given.

    .venv/bin/python benchmarks/plan_paper.py              # GPT-4o, o3-mini, o4-mini (the paper's) and DeepSeek-R1
    .venv/bin/python benchmarks/plan_paper.py --local      # the same grid against a local OpenAI-compatible server

Each line: the model's settings, then calls (expected / at most), prompt and completion tokens expected (reasoning
tokens included in the completion), USD expected and at most, and the plan's own time (the process's imports and
the first tokenizer load apart, given once at the start).
"""

from __future__ import annotations

import argparse
import os
import tempfile
import time

#: The paper's §4 settings per model (GPT-4o: temperature 0.7, β from logprobs; o-models: effort high, β 0.7),
#: and DeepSeek-R1 through its OpenAI-compatible API as an extra (its answer limit covers its reasoning).
PAPER_MODELS: list[tuple[str, str, dict[str, object]]] = [
    ("gpt-4o", "openai:gpt-4o", {"beta": "logprobs", "temperature": 0.7}),
    ("o3-mini", "openai:o3-mini", {"reasoning_effort": "high", "beta": 0.7}),
    ("o4-mini", "openai:o4-mini", {"reasoning_effort": "high", "beta": 0.7}),
    ("deepseek-r1", "openai:deepseek-reasoner", {"base_url": "https://api.deepseek.com", "beta": 0.7,
                                                  "max_tokens": 25_000}),
]
LOCAL: list[tuple[str, str, dict[str, object]]] = [
    ("llama_cpp.server (SmolLM2)", "openai:smollm2", {"base_url": "http://127.0.0.1:8080/v1", "beta": 0.7,
                                                      "max_tokens": 160}),
]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--config", default="paper")
    ap.add_argument("--local", action="store_true", help="a local server instead of the paper's models (priced $0)")
    ap.add_argument("--store", default=None)
    ap.add_argument("--cache-dir", default=None)
    args = ap.parse_args()
    os.environ.pop("OPENAI_API_KEY", None)  # a plan needs none
    os.environ.setdefault("CAUSALPLAN_CACHE_DIR", args.cache_dir or tempfile.mkdtemp(prefix="causalplan-plan-"))
    t0 = time.perf_counter()
    from causalplan.experiments import load_config
    from causalplan.experiments.config import LLMOverride
    from causalplan.experiments.plan import plan_experiment
    from causalplan.llm.pricing import price_table
    from causalplan.llm.tokens import counter_for

    counter_for("gpt-4o")
    print(f"imports and the o200k tokenizer: {time.perf_counter() - t0:.2f} s; load average {os.getloadavg()[0]:.2f}")
    models = LOCAL if args.local else PAPER_MODELS
    prices = price_table(["smollm2=0,0"] if args.local else None)
    for label, spec, options in models:
        t = time.perf_counter()
        exp = load_config(args.config, llm=LLMOverride(spec, dict(options)))
        plan = plan_experiment(exp, args.store, prices)
        wall = time.perf_counter() - t
        f, c = plan.total, plan.cost
        settings = " ".join(f"-o {k}={v}" for k, v in options.items())
        print(f"{label}: --llm {spec} {settings}")
        print(f"  {plan.episodes_llm - plan.episodes_llm_stored:,} LLM episodes to play; calls {f.calls_expected:,.0f} expected, "
              f"{f.calls_worst:,} at most; prompt tokens {f.prompt_tokens_paid_expected:,.0f} expected "
              f"({f.prompt_tokens_paid_worst:,} at most); completion {f.completion_tokens_paid_expected:,.0f} expected "
              f"(reasoning {f.reasoning_tokens_paid_expected:,.0f}); "
              f"USD {'?' if c.expected is None else f'{c.expected:,.2f}'} expected, "
              f"{'?' if c.worst is None else f'{c.worst:,.2f}'} at most; tokens by {plan.planners[0].tokens_how}; "
              f"plan {wall:.2f} s (load and plan)")
        for p in plan.planners:
            print(f"    {p.planner}: calls {p.figures.calls_expected:,.0f} expected ({p.calls_how.split(' (')[0]}), "
                  f"USD {'?' if p.cost.expected is None else f'{p.cost.expected:,.2f}'}")


if __name__ == "__main__":
    main()
