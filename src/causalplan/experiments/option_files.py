"""Planner options that name files: resolved against the config's folder, and hashed by their content.

The LLM backend's declaration says which options are input files (``scripted:FILE``, ``gguf:PATH``,
``PATH.gguf``, ``model_path``); the config hash follows their content, not their path.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from causalplan.digest import file_digest
from causalplan.errors import ConfigError
from causalplan.llm.backends.registry import match_spec, spec_files, with_spec_files


def option_file_digests(options: dict[str, Any]) -> dict[str, str]:
    """{option: content digest} for the input files the options name — those the LLM backend's
    declaration calls files (``scripted:FILE``, ``gguf:PATH``, ``PATH.gguf``, ``model_path``) —
    so the config hash follows the files' content (not their path)."""
    out: dict[str, str] = {}
    for key, text in sorted(_declared_files(options).items()):
        try:
            path = Path(text).expanduser()
            if path.is_file():
                out[key] = file_digest(path)[:16]
        except (OSError, ValueError) as exc:
            raise ConfigError(f"option {key}: cannot read {text}: {exc}") from None
    return out


def _declared_files(options: dict[str, Any]) -> dict[str, str]:
    """{option: path} for the input files the LLM backend of ``options`` declares (the spec's and the options')."""
    spec = options.get("llm")
    if not isinstance(spec, str):
        return {}
    try:
        info = match_spec(spec)[0]
        found = spec_files(spec)
    except ConfigError:
        return {}
    out = {"llm" if len(found) == 1 else f"llm.{k}": v for k, v in found.items()}
    out.update({k: v for k, v in options.items() if k in info.files and isinstance(v, str) and v.strip()})
    return out


def resolve_option_files(
    info: Any, options: dict[str, Any], base_dir: Path | None
) -> tuple[dict[str, Any], dict[str, Any]]:
    """The options with relative file paths resolved against the config's folder (like objects;
    else the working directory), and what the hash takes for them instead of the absolute path."""
    def resolve(text: str, output: bool = False) -> str:
        path = Path(text.strip()).expanduser()
        if path.is_absolute():
            return str(path)
        if base_dir is not None and ((base_dir / path).exists() or (output and not path.exists())):
            return str((base_dir / path).resolve())
        return str(path.resolve()) if path.exists() else text  # a missing input file: the error names it as written

    out, hashed = dict(options), {}
    spec = options.get("llm")
    if info.declares("llm") and isinstance(spec, str):
        try:
            backend = match_spec(spec)[0]
        except ConfigError:
            backend = None  # reported by the planner's validation
        if backend is not None:
            out["llm"] = with_spec_files(spec, resolve)
            hashed["llm"] = with_spec_files(spec, lambda t: Path(t.strip()).name)
            for key in backend.files:
                if isinstance(options.get(key), str) and options[key].strip():
                    out[key], hashed[key] = resolve(options[key]), Path(options[key].strip()).name
    if info.declares("cache_path") and isinstance(options.get("cache_path"), str) and options["cache_path"].strip():
        out["cache_path"], hashed["cache_path"] = resolve(options["cache_path"], output=True), options["cache_path"]
    return out, {k: v for k, v in hashed.items() if out[k] != v}
