"""The tables of the report of the mixed store (:func:`report_helpers.make_mixed_store`), as golden files.

``python tests/report/golden_report.py`` writes them into ``tests/golden/report_mixed/``; the files there were
written by the report as it was before it read its store in one streamed pass (commit a95b0a6, which held every
row in memory and summed them with numpy), so that ``test_report_golden`` fails if an aggregate of the streamed
report differs from that one.
"""

from __future__ import annotations

import re
import sys
import tempfile
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from report_helpers import make_mixed_store

GOLDEN = Path(__file__).resolve().parents[1] / "golden" / "report_mixed"


def tables(out: Path) -> dict[str, str]:
    """The report's tables in ``out`` by file name: every CSV, and ``report.md`` without its config hash (it
    hashes the scripted LLM's path, a temporary file)."""
    found = {p.name: p.read_text(encoding="utf-8") for p in sorted(out.glob("*.csv"))}
    md = (out / "report.md").read_text(encoding="utf-8")
    found["report.md"] = re.sub(r"\(config [0-9a-f]+\)", "(config HASH)", md)
    return found


def report_tables(folder: Path, store: str | None = None) -> dict[str, str]:
    """The tables of the report of the mixed store, written into ``store`` (default: a SQLite file in ``folder``)."""
    from causalplan.report import build_report

    store = make_mixed_store(folder / "store", store)
    build_report(store, folder / "out", max_log_episodes=20)
    return tables(folder / "out")


def main() -> int:
    with tempfile.TemporaryDirectory() as tmp:
        found = report_tables(Path(tmp))
    GOLDEN.mkdir(parents=True, exist_ok=True)
    for name, text in found.items():
        (GOLDEN / name).write_text(text, encoding="utf-8")
    print(f"wrote {', '.join(found)} into {GOLDEN}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
