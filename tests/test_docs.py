"""The documentation site builds with ``mkdocs build --strict`` (a broken link, anchor or reference fails), and
its reference pages are generated from the code: every command and option, every built-in planner and backend
option, every field of the object file and the experiment config."""

from __future__ import annotations

import os
import re
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
ENV = {**os.environ, "NO_MKDOCS_2_WARNING": "1", "DISABLE_MKDOCS_2_WARNING": "true"}


def _mkdocs() -> list[str]:
    pytest.importorskip("mkdocs", reason="the docs extra is not installed (pip install 'causalplan[docs]')")
    return [sys.executable, "-m", "mkdocs"]


def _build(root: Path, site: Path) -> subprocess.CompletedProcess[str]:
    return subprocess.run([*_mkdocs(), "build", "--strict", "-f", str(root / "mkdocs.yml"), "-d", str(site)],
                          capture_output=True, text=True, timeout=600, cwd=root, env=ENV)


def test_the_site_builds_strict(tmp_path: Path) -> None:
    done = _build(ROOT, tmp_path / "site")
    assert done.returncode == 0, done.stderr[-4000:]
    for page in ("reference/cli", "reference/planners", "reference/backends", "reference/python-api",
                 "reference/object-file", "reference/config", "design", "decisions", "getting-started"):
        assert (tmp_path / "site" / page / "index.html").is_file(), page
    api = (tmp_path / "site" / "reference" / "python-api" / "index.html").read_text(encoding="utf-8")
    assert "make_planner" in api and "register_backend" in api and "fetch" in api  # mkdocstrings read the code
    design = (tmp_path / "site" / "design" / "index.html").read_text(encoding="utf-8")
    for anchor in ("objects", "rewards", "belief", "hybrid", "case-1", "case-2", "case-3", "pomcp", "grid"):
        assert f'id="{anchor}"' in design, anchor  # the anchors code comments and the report cite


def test_a_broken_link_fails_the_build(tmp_path: Path) -> None:
    copy = tmp_path / "repo"
    shutil.copytree(ROOT / "docs", copy / "docs")
    shutil.copytree(ROOT / "scripts", copy / "scripts")
    shutil.copy(ROOT / "mkdocs.yml", copy / "mkdocs.yml")
    (copy / "src").symlink_to(ROOT / "src")
    page = copy / "docs" / "getting-started.md"
    page.write_text(page.read_text(encoding="utf-8") + "\nSee [the missing page](no-such-page.md).\n", encoding="utf-8")
    done = _build(copy, tmp_path / "site")
    assert done.returncode != 0 and "no-such-page.md" in done.stderr


def test_every_page_of_docs_is_in_the_nav() -> None:
    nav = (ROOT / "mkdocs.yml").read_text(encoding="utf-8")
    pages = {p.relative_to(ROOT / "docs").as_posix() for p in (ROOT / "docs").rglob("*.md")}
    missing = {p for p in pages if not re.search(rf":\s*{re.escape(p)}\s*$", nav, flags=re.M)}
    assert not missing, f"pages not in mkdocs.yml's nav: {sorted(missing)}"


# ----- the generated reference -------------------------------------------------------------------
@pytest.fixture(scope="module")
def reference(tmp_path_factory: pytest.TempPathFactory) -> dict[str, str]:
    out = tmp_path_factory.mktemp("reference")
    done = subprocess.run([sys.executable, str(ROOT / "scripts" / "docs_reference.py"), str(out)],
                          capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr
    return {p.relative_to(out).as_posix(): p.read_text(encoding="utf-8") for p in out.rglob("*.md")}


def test_the_cli_reference_has_every_command_and_option(reference: dict[str, str]) -> None:
    import typer.main

    from causalplan.cli import app

    page = reference["reference/cli.md"]

    def walk(command: object, path: list[str]) -> None:
        assert f"## `{' '.join(path)}`" in page, path
        for param in getattr(command, "params", []):
            for opt in getattr(param, "opts", []):
                if opt.startswith("-"):
                    assert opt in page, (path, opt)
        for name, sub in getattr(command, "commands", {}).items():
            walk(sub, [*path, name])

    walk(typer.main.get_command(app), ["causalplan"])
    for command in ("data get", "doctor", "experiment run", "assist"):
        assert f"## `causalplan {command}`" in page


def test_the_planner_and_backend_references_have_every_option(reference: dict[str, str]) -> None:
    from causalplan.llm.backends import registry as backends
    from causalplan.planners import registry as planners

    page = reference["reference/planners.md"]
    for info in planners.BUILTIN:
        assert f"| `{info.name}` |" in page
        for option in info.options.model_fields:
            assert f"| `{option}` |" in page and re.search(rf"^  {re.escape(option)} ", page, flags=re.M), (info.name, option)
    page = reference["reference/backends.md"]
    for binfo in backends.BUILTIN:
        for form in binfo.forms:
            assert f"`{form.form}`" in page
        for option in binfo.options.model_fields:
            assert f"`{option}`" in page, (binfo.name, option)


def test_the_schema_references_have_every_field(reference: dict[str, str]) -> None:
    from causalplan.experiments.config_schema import ExperimentConfig, PlannerSpec
    from causalplan.objects.spec import AssemblySpec, ObjectFile, PartSpec, TroubleshootingSpec

    for page, models in (("reference/object-file.md", (ObjectFile, PartSpec, AssemblySpec, TroubleshootingSpec)),
                         ("reference/config.md", (ExperimentConfig, PlannerSpec))):
        text = reference[page]
        for model in models:
            assert f"## {model.__name__}" in text
            for field in model.model_fields:
                assert f"| `{field}` |" in text, (page, model.__name__, field)
