"""The response cache keys a plugin backend's answers on the plugin's distribution (name, version; for an
editable install a digest of its code), so a new version of a plugin is asked again, never served the old
version's answers; a built-in backend's keys are those earlier versions wrote (their caches stay valid)."""

from __future__ import annotations

import json
import shutil
import sys
from pathlib import Path

import pytest

from causalplan.llm.backends.base import LLMRequest, Message
from causalplan.llm.backends.registry import BACKENDS, resolve_spec
from causalplan.llm.cache import CachedBackend
from causalplan.objects import load_object
from causalplan.planners import make_planner, run_episode
from causalplan.planners.record import HybridLog, LLMLog
from causalplan.pomdp import make_problems
from plugin_site import add_dist

REQ = LLMRequest(messages=(Message(role="user", content="hi"),))

PLUGIN = '''
from pydantic import Field

from causalplan.llm.backends.base import Backend, LLMResponse
from causalplan.llm.backends.registry import BackendInfo, SpecForm
from causalplan.options import Options

ANSWER = {answer!r}


class WordOptions(Options):
    word: str = Field(description="Ignored: the answer is the module's.")


class Word(Backend):
    name = "word"

    def __init__(self, word):
        self.model = word

    def generate(self, request):
        return LLMResponse(text=ANSWER, model=self.model)


WORD = BackendInfo("word", "Answers the module's answer.", (SpecForm("word:WORD", r"word:(?P<word>.+)"),),
                   WordOptions, "cp_word_cache:Word")
'''

ANSWER = '{{"reasoning": "r", "next_step": {{"action": "Replace", "parts": ["{part}"]}}}}'


def cached(backend: object) -> CachedBackend:
    while not isinstance(backend, CachedBackend):
        backend = backend.inner  # type: ignore[attr-defined]
    return backend


class Site:
    """A plugin on sys.path whose code and version a test changes, as an upgrade would."""

    def __init__(self, root: Path, monkeypatch: pytest.MonkeyPatch):
        self.root = root
        self.dist: Path | None = None
        monkeypatch.syspath_prepend(str(root))
        monkeypatch.setattr(sys, "dont_write_bytecode", True)  # the module is rewritten: never a stale .pyc

    def install(self, version: str, part: str, *, editable: bool = False) -> None:
        if self.dist is not None:
            shutil.rmtree(self.dist)
        (self.root / "cp_word_cache").mkdir(parents=True, exist_ok=True)
        (self.root / "cp_word_cache" / "__init__.py").write_text(PLUGIN.format(answer=ANSWER.format(part=part)),
                                                                encoding="utf-8")
        self.dist = add_dist(self.root, "cp-word-cache", version,
                             {"causalplan.llm_backends": {"word": "cp_word_cache:WORD"}}, editable=editable)
        sys.modules.pop("cp_word_cache", None)
        BACKENDS.rescan()


@pytest.fixture
def site(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> Site:
    yield Site(tmp_path / "site", monkeypatch)
    sys.modules.pop("cp_word_cache", None)


def _answers(cache_path: Path) -> tuple[list[str], list[bool]]:
    """The actions the llm planner took on the wall lamp's Cord fault (one episode), and which were cache hits."""
    (problem,) = make_problems(load_object("wall_lamp"), "troubleshooting", ["Cord"])
    planner = make_planner("llm", llm="word:x", cache=True, cache_path=str(cache_path))
    record = run_episode(problem, planner, seed=0)
    calls = [s.info.llm for s in record.steps if isinstance(s.info, LLMLog | HybridLog)]
    return [s.action for s in record.steps], [c.cache_hit for c in calls]


def test_a_new_version_of_a_backend_plugin_is_asked_again_not_served_the_old_answers(site: Site, tmp_path: Path) -> None:
    cache = tmp_path / "cache.sqlite"
    site.install("1.0", "Cord")
    assert _answers(cache) == (["Replace(Cord)"], [False])
    assert _answers(cache) == (["Replace(Cord)"], [True])  # the same version: from the cache
    site.install("1.1", "Lightbulb")  # the upgrade answers otherwise
    actions, hits = _answers(cache)
    assert actions[0] == "Replace(Lightbulb)" and not hits[0]  # before: Replace(Cord), from 1.0's cache
    site.install("1.0", "Cord")  # back to 1.0: its answers are still there
    assert _answers(cache) == (["Replace(Cord)"], [True])


def test_the_key_holds_the_plugins_distribution_and_for_an_editable_install_its_code(site: Site) -> None:
    site.install("1.0", "Cord")
    resolved = resolve_spec("word:x")
    assert resolved.cache_plugin() == {"name": "cp-word-cache", "version": "1.0"}
    site.install("1.0", "Cord", editable=True)
    first = resolve_spec("word:x").cache_plugin()
    assert first is not None and first.keys() == {"name", "version", "source_sha256"}
    assert resolve_spec("word:x").cache_plugin() == first  # the same code: the same key
    site.install("1.0", "Lightbulb", editable=True)  # edited in place, no new version (pip install -e)
    second = resolve_spec("word:x").cache_plugin()
    assert second is not None and second["version"] == "1.0" and second["source_sha256"] != first["source_sha256"]


def test_built_in_backends_keep_the_keys_earlier_versions_stored(tmp_path: Path) -> None:
    """Hand-copied from the version before the plugin was part of the key: a stored cache stays valid."""
    answers = tmp_path / "answers.json"
    answers.write_text(json.dumps(['{"reasoning": "r", "next_step": {"action": "Replace", "parts": ["Cord"]}}']))
    keys = {}
    for spec, options in ((f"scripted:{answers}", {}), ("openai:gpt-4o", {"base_url": "http://127.0.0.1:9/v1"})):
        planner = make_planner("llm", llm=spec, cache=True, cache_path=str(tmp_path / "c.sqlite"), **options)
        assert cached(planner.backend).plugin == {}
        keys[spec.partition(":")[0]] = cached(planner.backend).key(REQ)
    assert keys == {"scripted": "0b024ad3a85ed87b066fbb82120c5f17d3dec7da15b174e23a669c7f37d2ddc9",
                    "openai": "0b60da1c3b435799748a5d62df5110c40da8d026d61a9fd753d08b64dc4f914d"}
