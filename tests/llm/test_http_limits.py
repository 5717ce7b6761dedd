"""Every HTTP answer is read with a limit on the bytes decoded: a 3 MB gzip body that unpacks
to 700 MiB, the same bomb as an HTTP 500, and a 700 MiB uncompressed body are each given up at
``MAX_RESPONSE_BYTES`` (16 MiB) as a malformed response — retried, then one clear error — and the client's
memory stays small. The client runs in a child process, which reports its own peak RSS (``VmHWM``)."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest
from fake_server import MEMORY_CLIENT, fake_server, gzip_bomb

pytest.importorskip("openai")

#: Peak RSS the client may reach (the issue's bound; it took 2.25 GB before the limit).
MAX_RSS_MB = 300


@pytest.fixture(scope="module", autouse=True)
def _bomb() -> None:
    gzip_bomb(700)  # made once (about 2 s), before any server answers with it


@pytest.mark.parametrize("mode", ["gzip-bomb", "gzip-bomb-500", "huge-body"])
def test_a_huge_decoded_answer_is_a_fault_and_memory_stays_small(mode: str, tmp_path: Path) -> None:
    with fake_server(mode, bomb_mib=700) as srv:
        env = {"PYTHONPATH": str(Path(__file__).resolve().parents[2] / "src"), "PATH": "/usr/bin:/bin",
               "CAUSALPLAN_CACHE_DIR": str(tmp_path)}
        proc = subprocess.run([sys.executable, "-c", MEMORY_CLIENT, srv.url], capture_output=True, text=True, timeout=120,
                              env=env)
        calls = srv.chat_calls
    assert proc.returncode == 0, proc.stderr
    result = json.loads(proc.stdout.strip().splitlines()[-1])
    outcome = result["outcome"]
    assert outcome.startswith("BackendError: ") and "gave up after 2 attempts" in outcome, outcome
    assert "malformed response: a body larger than 16,777,216 bytes decoded" in outcome, outcome
    assert calls == 2  # retried like the other malformed answers
    assert result["max_rss_mb"] < MAX_RSS_MB, result


def test_an_ordinary_answer_still_reads(tmp_path: Path) -> None:
    from causalplan.llm.backends.base import LLMRequest, Message
    from causalplan.llm.backends.openai_compat import OpenAICompatBackend

    with fake_server(["huge-answer", "ok"]) as srv:  # 2 MB, under the limit: cut at 200,000 characters as before
        backend = OpenAICompatBackend("fake", base_url=srv.url, timeout_s=30)
        request = LLMRequest(messages=(Message(role="user", content="hi"),))
        big = backend.generate(request)
        assert big.finish_reason == "length" and len(big.text) == 200_000
        assert backend.generate(request).finish_reason == "stop"
