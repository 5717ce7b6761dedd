"""No code comment, doc, help text or report cites a document a reader does not have: no "DESIGN §N" (the
semantics are docs/design.md, cited by its anchors: ``docs/design.md#hybrid``), no numbered issue ("issue 21",
"issues 18, 21"), no helper's branch name ("h19c"). Say what the code does and why instead.

It reads the files as they are in the checkout — src/ (code, help text, the report's templates), docs/, the
README, scripts/, .ci/, tests/ and benchmarks/ — so a citation added on any branch fails here before it is
merged. This file is not read (it holds examples).
"""

from __future__ import annotations

import re
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
SCANNED = [ROOT / "src", ROOT / "docs", ROOT / "README.md", ROOT / "scripts", ROOT / ".ci", ROOT / "mkdocs.yml",
           ROOT / "tests", ROOT / "benchmarks"]
SELF = Path(__file__).resolve()  # this file holds the pattern's examples
SUFFIXES = {".py", ".md", ".yaml", ".yml", ".html", ".sh", ".txt", ".toml", ".css", ".js", ""}

CITATION = re.compile(
    r"(?-i:DESIGN(?:\.md)?\s*§|DESIGN\.md)"  # the specification behind the issues, not in this repository
    r"|\bissues?\s*#?\d+"  # issue 21, issues 18, 21, issue #7
    r"|\b(?:before|since|after|as of)\s+#\d+"  # since #21
    r"|\bh(?!11\b)\d{2}[a-z]?\b",  # a helper's branch (h17b, h19c); not h11, the HTTP library uvicorn runs on
    re.IGNORECASE,
)


def _files() -> list[Path]:
    out = []
    for base in SCANNED:
        if base.is_file():
            out.append(base)
        elif base.is_dir():
            out += [p for p in sorted(base.rglob("*")) if p.is_file() and p.suffix in SUFFIXES
                    and not any(part == "__pycache__" or part.endswith(".egg-info") for part in p.parts)]
    return [p for p in out if p.resolve() != SELF]


def citations(text: str) -> list[tuple[int, str]]:
    """(line, the citation) for each citation in ``text``."""
    return [(text.count("\n", 0, m.start()) + 1, m.group(0)) for m in CITATION.finditer(text)]


def test_the_pattern_finds_what_it_must_and_nothing_else() -> None:
    found = [c for _, c in citations("as before issue 21 (DESIGN §5a); issues 18, 21; Issue 11 §2; since #21; h19c\n"
                                     "DESIGN.md says; see docs/design.md#hybrid; a 2-issue fix; shape (h, w); h1 html; "
                                     "import h11; h11a")]
    assert found == ["issue 21", "DESIGN §", "issues 18", "Issue 11", "since #21", "h19c", "DESIGN.md", "h11a"]


def test_no_file_cites_an_issue_or_the_design_spec() -> None:
    bad = []
    for path in _files():
        try:
            text = path.read_text(encoding="utf-8")
        except UnicodeDecodeError:
            continue
        bad += [f"  {path.relative_to(ROOT)}:{line}: {cite!r}" for line, cite in citations(text)]
    assert not bad, ("citations a reader cannot look up (say what the code does and why, or cite a docs/design.md "
                     "anchor):\n" + "\n".join(bad))
