"""How wide the HTML report is in a 1,280 px browser window (the target: no horizontal overflow).

Stores a small grid with scripted LLM planners (every failure class: the failure table and LLM
decision logs that once made the page 1,641 px wide) and greedy, builds the report, and has headless Chromium
report the document's scroll width at --window-size=1280,800 (a viewport of 1,265 px beside a
scrollbar). A width above the viewport is horizontal overflow.

    .venv/bin/python benchmarks/report_width.py [--src PATH]   # --src: the causalplan sources to build with
"""

from __future__ import annotations

import argparse
import json
import os
import re
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

import yaml

ROOT = Path(__file__).resolve().parents[1]
PROBE = ("<script>window.addEventListener('load',()=>{document.body.dataset.documentWidth=String("
         "Math.max(document.documentElement.scrollWidth,document.body.scrollWidth))});</script></body>")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--src", type=Path, default=ROOT / "src", help="the causalplan sources to build the report with")
    args = parser.parse_args()
    browser = shutil.which("chromium") or shutil.which("chromium-browser")
    if browser is None:
        sys.exit("chromium is not installed")
    folder = Path(tempfile.mkdtemp(prefix="report-width-"))
    answers = json.loads((ROOT / "tests" / "fixtures" / "failure_answers.json").read_text(encoding="utf-8"))["llm"]
    (folder / "answers.json").write_text(json.dumps([a["text"] for a in answers]), encoding="utf-8")
    scripted = f"scripted:{folder / 'answers.json'}"
    config = {"name": "width", "objects": ["wall_lamp"], "tasks": ["troubleshooting"], "runs": 1, "seed": 1, "faults": 2,
              "planners": [{"name": "llm", "options": {"llm": scripted}}, {"name": "llm+hcm", "options": {"llm": scripted}},
                           {"name": "greedy"}]}
    (folder / "width.yaml").write_text(yaml.safe_dump(config), encoding="utf-8")
    env = {**os.environ, "PYTHONPATH": str(args.src)}
    for cmd in (["experiment", "run", str(folder / "width.yaml"), "--store", str(folder / "w.sqlite"), "--no-progress",
                 "--workers", "1"],
                ["report", str(folder / "w.sqlite"), "--out", str(folder / "out")]):
        subprocess.run([sys.executable, "-m", "causalplan", *cmd], env=env, check=True, capture_output=True, timeout=600)
    page = (folder / "out" / "report.html").read_text(encoding="utf-8")
    probe = folder / "out" / "probe.html"
    probe.write_text(page.replace("</body>", PROBE), encoding="utf-8")
    dom = subprocess.run([browser, "--headless", "--no-sandbox", "--disable-gpu", f"--user-data-dir={folder / 'profile'}",
                          "--window-size=1280,800", "--dump-dom", probe.resolve().as_uri()],
                         capture_output=True, text=True, timeout=120)
    width = re.search(r'data-document-width="(\d+)"', dom.stdout)
    print(f"sources {args.src}: document width {width.group(1) if width else '?'} px in a 1280 px window")


if __name__ == "__main__":
    main()
