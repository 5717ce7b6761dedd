"""Regenerate the README's generated tables (planners and their options, LLM backends) from the registries.

Usage: python scripts/readme_tables.py   (rewrites README.md in place; tests/planners/test_options.py checks them)
"""

from __future__ import annotations

import re
from pathlib import Path

from causalplan.llm.backends import registry as backends
from causalplan.planners import registry as planners

README = Path(__file__).resolve().parent.parent / "README.md"


def main() -> None:
    text = README.read_text(encoding="utf-8")
    for marker, table in (("planners", planners.markdown_table), ("backends", backends.markdown_table)):
        pattern = re.compile(rf"(<!-- {marker}:start -->\n)(.*?)(<!-- {marker}:end -->)", re.S)
        text = pattern.sub(lambda m, t=table: m.group(1) + t() + m.group(3), text)
    README.write_text(text, encoding="utf-8")


if __name__ == "__main__":
    main()
