"""The documentation site's reference pages, generated from the code at every build (never kept by hand).

mkdocs-gen-files runs this file during ``mkdocs build`` (``mkdocs.yml``: ``plugins: gen-files``) and the pages
it writes exist only in the built site:

- ``reference/cli.md``: every command of the typer app, its usage, arguments and options (with their help,
  types and defaults, as ``--help`` shows them);
- ``reference/planners.md`` and ``reference/backends.md``: the built-in planners and LLM backends with every
  option, from their declarations (the registries' ``markdown_table``) and their listings (``causalplan planners``);
- ``reference/object-file.md`` and ``reference/config.md``: the object file's and the experiment config's
  schemas, from their pydantic models.

``python scripts/docs_reference.py OUT`` writes the same pages into the folder OUT (what the tests read).
"""

from __future__ import annotations

import json
import sys
from collections.abc import Callable
from pathlib import Path
from typing import Any


# ----- the command line ----------------------------------------------------------------------------
# typer vendors its own click: its commands and contexts are read by duck typing, never by isinstance.
def _commands(command: Any, path: list[str], ctx: Any) -> list[tuple[list[str], Any, Any]]:
    out = [(path, command, ctx)]
    for name, sub in sorted(getattr(command, "commands", {}).items()):
        if not sub.hidden:
            out += _commands(sub, [*path, name], sub.context_class(sub, info_name=name, parent=ctx))
    return out


def _first_paragraph(text: str | None) -> str:
    return (text or "").strip().split("\n\n")[0]


def _cell(text: str) -> str:
    return " ".join(text.split()).replace("|", "\\|")


def cli_page() -> str:
    import typer.main

    from causalplan.cli import app

    root = typer.main.get_command(app)
    ctx = root.context_class(root, info_name="causalplan")
    lines = ["# Command line", "", "Every command of `causalplan`, with its arguments and options, as `--help` shows them.",
             "Generated from the command line itself (`scripts/docs_reference.py`).", ""]
    for path, command, cctx in _commands(root, ["causalplan"], ctx):
        name = " ".join(path)
        lines += [f"## `{name}`", ""]
        if command.help:
            lines += [command.help.strip().replace("\b\n", ""), ""]
        lines += ["```text", f"{name} {' '.join(command.collect_usage_pieces(cctx))}".rstrip(), "```", ""]
        if hasattr(command, "commands"):
            subs = [(n, c) for n, c in sorted(command.commands.items()) if not c.hidden]
            lines += ["| command | what it does |", "|---|---|"]
            lines += [f"| [`{n}`](#{'-'.join([*path, n])}) | {_cell(_first_paragraph(c.help))} |" for n, c in subs]
            lines.append("")
        rows = []
        for param in command.params:
            record = param.get_help_record(cctx)
            if record is None:
                continue
            opts, help_text = record
            rows.append(f"| `{_cell(opts)}` | {_cell(help_text)} |")
        if rows:
            lines += ["| argument / option | description |", "|---|---|", *rows, ""]
    return "\n".join(lines)


# ----- planners and backends ------------------------------------------------------------------------
def _registry_page(title: str, intro: str, table: str, command: str, listing: str) -> str:
    """A registry's page: what it is, its Markdown table, and the listing its command prints."""
    return "\n".join([f"# {title}", "", intro, "", table, f"## As `{command}` lists them", "", "```text", listing.rstrip(),
                      "```", ""])


def planners_page() -> str:
    from causalplan.planners import registry

    return _registry_page(
        "Planners",
        "The built-in planners and their options, from their declarations (`causalplan.planners.builtin`). Set an "
        "option with a flag (`--alpha`), `-o key=value`, `options:` in an experiment config, or "
        "`make_planner(name, **options)`; plugins add planners ([the plugins tutorial](../plugins.md)).",
        registry.markdown_table(), "causalplan planners", registry.text_listing([p.name for p in registry.BUILTIN]),
    )


def backends_page() -> str:
    from causalplan.llm.backends import registry

    return _registry_page(
        "LLM backends",
        "The built-in LLM backends (`--llm SPEC`, the planner option `llm`), the spec forms each answers to and its "
        "options, from their declarations (`causalplan.llm.backends.builtin`). Set a backend option with "
        "`-o key=value` or its flag.",
        registry.markdown_table(), "causalplan backends", registry.text_listing([b.name for b in registry.BUILTIN]),
    )


# ----- schemas --------------------------------------------------------------------------------------
def _type(schema: dict[str, Any]) -> str:
    if "$ref" in schema:
        name = schema["$ref"].rsplit("/", 1)[-1]
        return f"[{name}](#{name.lower()})"
    if "anyOf" in schema:
        return " or ".join(dict.fromkeys(_type(s) for s in schema["anyOf"]))
    if "enum" in schema:
        return "one of " + ", ".join(f"`{json.dumps(v)}`" for v in schema["enum"])
    if "const" in schema:
        return f"`{json.dumps(schema['const'])}`"
    kind = schema.get("type")
    if kind == "array":
        items = schema.get("items")
        if isinstance(items, dict) and items:
            return f"list of {_type(items)}"
        if "prefixItems" in schema:
            return "[" + ", ".join(_type(s) for s in schema["prefixItems"]) + "]"
        return "list"
    if kind == "object":
        extra = schema.get("additionalProperties")
        return f"mapping to {_type(extra)}" if isinstance(extra, dict) and extra else "mapping"
    if kind == "null":
        return "null"
    return str(kind or "any")


def _model_rows(schema: dict[str, Any]) -> list[str]:
    required = set(schema.get("required", []))
    rows = ["| field | type | required | default | description |", "|---|---|---|---|---|"]
    for name, field in schema.get("properties", {}).items():
        default = f"`{json.dumps(field['default'])}`" if "default" in field else ""
        rows.append(f"| `{name}` | {_cell(_type(field))} | {'yes' if name in required else ''} | {_cell(default)} | "
                    f"{_cell(field.get('description', ''))} |")
    return rows


def schema_page(title: str, intro: str, model: Any) -> str:
    schema = model.model_json_schema()
    lines = [f"# {title}", "", intro, "", f"## {schema.get('title', model.__name__)}", ""]
    if schema.get("description"):
        lines += [" ".join(schema["description"].split()), ""]
    lines += [*_model_rows(schema), ""]
    for name, sub in schema.get("$defs", {}).items():
        lines += [f"## {name}", ""]
        if sub.get("description"):
            lines += [" ".join(sub["description"].split()), ""]
        if "properties" in sub:
            lines += [*_model_rows(sub), ""]
        else:
            lines += [f"{_cell(_type(sub))}", ""]
    lines += ["## The JSON schema", "", "```json", json.dumps(schema, indent=2, ensure_ascii=False), "```", ""]
    return "\n".join(lines)


def object_file_page() -> str:
    from causalplan.objects.spec import ObjectFile

    return schema_page(
        "Object file",
        "An object is one YAML file (the built-in ones are in `src/causalplan/objects/data/`; the "
        "[own-object tutorial](../tutorials/own-object.md) writes one). A pair is a list of two part names, a "
        "troubleshooting entry a part name or a pair. Generated from `causalplan.objects.spec.ObjectFile`.",
        ObjectFile,
    )


def config_page() -> str:
    from causalplan.experiments.config_schema import ExperimentConfig

    return schema_page(
        "Experiment config",
        "An experiment is one YAML file (`causalplan experiment run FILE`), or a shipped preset "
        "(`causalplan experiment list-presets`). Generated from `causalplan.experiments.config_schema.ExperimentConfig`.",
        ExperimentConfig,
    )


PAGES: dict[str, Callable[[], str]] = {
    "reference/cli.md": cli_page,
    "reference/planners.md": planners_page,
    "reference/backends.md": backends_page,
    "reference/object-file.md": object_file_page,
    "reference/config.md": config_page,
}


def write(open_file: Callable[[str], Any]) -> None:
    for name, page in PAGES.items():
        with open_file(name) as out:
            out.write(page())


if __name__ == "__main__" and len(sys.argv) == 2:
    target = Path(sys.argv[1])

    def _open(name: str) -> Any:
        (target / name).parent.mkdir(parents=True, exist_ok=True)
        return (target / name).open("w", encoding="utf-8")

    write(_open)
else:  # run by mkdocs-gen-files during the build
    import mkdocs_gen_files

    write(lambda name: mkdocs_gen_files.open(name, "w"))
