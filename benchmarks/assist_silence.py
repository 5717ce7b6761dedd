"""How long a person waits in silence: `causalplan assist` in a pseudo-terminal (pexpect), the time from
spawning the process to the first frame of the working line, to the session's header, and to the
first step on the screen, and (``--answers N``) the longest gap between an answer and the next
thing on the screen; beside them the bare interpreter's start in the same pseudo-terminal (``python -c
"print('ready')"``, median of three: what the first frame is compared with in
tests/assist/test_assist_terminal.py). Prints the load average beside the figures (they move with the
machine's load). The LLM's response cache is a fresh temporary folder each time.

    .venv/bin/python benchmarks/assist_silence.py                       # llm+hcm, the embedded model
    .venv/bin/python benchmarks/assist_silence.py --llm scripted:tests/assist/wall_lamp_answers.json
    .venv/bin/python benchmarks/assist_silence.py --web [--causal-model llm:smollm2]

``--web``: the browser instead (``causalplan serve``'s app in this process, Starlette's TestClient): how
long Start's POST takes to answer, how long until the first step's page is there (following the working
pages as a browser would), then for each of ``--answers`` answers how long until a page is there, whether
that page keeps the step just answered on screen while the next one is planned, and how long until the
next step's page.
"""

from __future__ import annotations

import argparse
import os
import re
import statistics
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import pexpect

SRC = Path(__file__).resolve().parents[1] / "src"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--planner", default="llm+hcm")
    ap.add_argument("--llm", default="smollm2")
    ap.add_argument("--object", default="wall_lamp")
    ap.add_argument("--answers", type=int, default=2, help="answers 'n' given after the first step")
    ap.add_argument("--web", action="store_true", help="time the web app's Start instead of the terminal")
    ap.add_argument("--causal-model", default="expert", help="with --web: the form's causal model")
    args = ap.parse_args()
    # the LLM's answers are cached: a fresh cache, so a rerun measures the model's work again
    os.environ["CAUSALPLAN_CACHE_DIR"] = tempfile.mkdtemp(prefix="assist-silence-cache-")
    if args.web:
        web(args)
        return
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(SRC), os.environ.get("PYTHONPATH", "")])}
    bare = []
    for _ in range(3):
        t0 = time.monotonic()
        probe = pexpect.spawn(sys.executable, ["-c", "print('ready')"], env=env, encoding="utf-8", timeout=120)
        probe.expect("ready")
        bare.append(time.monotonic() - t0)
        probe.expect(pexpect.EOF)
        probe.close()
    with tempfile.TemporaryDirectory() as tmp:
        cmd = ["-m", "causalplan", "assist", "--object", args.object, "--task", "troubleshooting", "--planner",
               args.planner, "--llm", args.llm, "--seed", "1", "--store", str(Path(tmp) / "a.sqlite")]
        t0 = time.monotonic()
        child = pexpect.spawn(sys.executable, cmd, env=env, encoding="utf-8", dimensions=(40, 120), timeout=600)
        child.expect(r"… \d+\.\d s")
        first_frame = time.monotonic() - t0
        child.expect("new session")
        header = time.monotonic() - t0
        child.expect(r"Step 1 · ")
        step1 = time.monotonic() - t0
        gaps = []
        for k in range(args.answers):
            child.expect(r"\[q\]uit > ")
            child.sendline("n")
            sent = time.monotonic()
            child.expect(r"… \d+\.\d s|Step \d+ · |Not solved|Solved")
            gaps.append(time.monotonic() - sent)
            child.expect(rf"Step {k + 2} · |Not solved|Solved")
        child.sendline("q")
        child.expect(pexpect.EOF)
    print(f"planner {args.planner}, llm {args.llm}, load average {os.getloadavg()[0]:.1f}")
    print(f"bare interpreter start:           {statistics.median(bare):.3f} s (median of 3)")
    print(f"first frame of the working line: {first_frame:.2f} s after spawning")
    print(f"session header:                   {header:.2f} s")
    print(f"step 1 on the screen:             {step1:.2f} s")
    if gaps:
        print(f"after an answer, the next thing on the screen: at most {max(gaps):.2f} s ({len(gaps)} answers)")


def web(args: argparse.Namespace) -> None:
    sys.path.insert(0, str(SRC))
    from starlette.testclient import TestClient

    from causalplan.assist.web import create_app

    with tempfile.TemporaryDirectory() as tmp:
        client = TestClient(create_app(str(Path(tmp) / "a.sqlite")), base_url="http://127.0.0.1")
        form = {"object": args.object, "task": "troubleshooting", "planner": args.planner, "llm": args.llm,
                "causal_model": args.causal_model, "seed": "1"}
        t0 = time.monotonic()
        page = client.post("/sessions", data=form, follow_redirects=False)
        answered = time.monotonic() - t0
        page, path = _follow(client, page)
        ready = time.monotonic() - t0
        answers = []
        for _ in range(args.answers):
            if 'id="suggestion"' not in page.text:
                break
            revision = re.search(r'name="revision" value="(\d+)"', page.text)
            number = re.search(r'name="step" value="(\d+)"', page.text)
            assert revision and number
            t1 = time.monotonic()
            sent = client.post(f"{path}/answer", data={"answer": "n", "revision": revision[1], "step": number[1]},
                               follow_redirects=False)
            first = client.get(sent.headers["location"], follow_redirects=False)
            shown = time.monotonic() - t1
            kept = 'id="answered"' in first.text or 'id="suggestion"' in first.text
            page, path = _follow(client, first, sent.headers["location"])
            answers.append((shown, kept, time.monotonic() - t1))
    step = "the first step" if 'id="suggestion"' in page.text or answers else f"a page without a step ({page.status_code})"
    print(f"web Start, planner {args.planner}, llm {args.llm}, causal model {args.causal_model}, "
          f"load average {os.getloadavg()[0]:.1f}")
    print(f"POST /sessions answered:          {answered:.2f} s")
    print(f"{step} on the page:         {ready:.2f} s")
    for k, (shown, kept, next_step) in enumerate(answers, start=1):
        print(f"answer {k}: a page after {shown:.2f} s (the answered step on it: {'yes' if kept else 'no'}); "
              f"the next step after {next_step:.2f} s")


def _follow(client: Any, page: Any, path: str = "") -> tuple[Any, str]:
    """Follow redirects and working pages as a browser would: the page with a step (or an end), and its path."""
    while page.status_code == 303 or 'id="working"' in page.text:
        if page.status_code == 303:
            path = page.headers["location"]
        else:
            time.sleep(0.05)
        page = client.get(path, follow_redirects=False)
    return page, path.split("?")[0]


if __name__ == "__main__":
    main()
