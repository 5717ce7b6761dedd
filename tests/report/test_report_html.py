"""The HTML report in a real browser: Debian's chromium, headless."""

from __future__ import annotations

import re
import shutil
import subprocess
from pathlib import Path

import matplotlib.image as mpimg
import pytest

from causalplan.experiments import Store
from causalplan.report import build_report

CHROMIUM_FLAGS = [
    "--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
    "--disable-background-networking", "--disable-component-update", "--disable-sync",
]


def _chromium() -> str:
    for name in ("chromium", "chromium-browser", "/usr/bin/chromium"):
        path = shutil.which(name)
        if path:
            return path
    pytest.skip("chromium is not installed (apt-get install chromium); the HTML report cannot be rendered")


def _run(browser: str, tmp_path: Path, *args: str) -> subprocess.CompletedProcess[str]:
    profile = tmp_path / f"profile-{len(list(tmp_path.glob('profile-*')))}"
    return subprocess.run([browser, *CHROMIUM_FLAGS, f"--user-data-dir={profile}", *args],
                          capture_output=True, text=True, timeout=120)


def test_report_renders_in_headless_chromium(report_store: Path, tmp_path: Path) -> None:
    browser = _chromium()
    result = build_report(report_store, tmp_path / "out")
    html = result.html.read_text(encoding="utf-8")
    assert "<script src" not in html and "<link" not in html and "http://" not in html.split("<svg")[0]
    url = result.html.resolve().as_uri()

    dom = _run(browser, tmp_path, "--dump-dom", url)
    assert dom.returncode == 0, dom.stderr[-2000:]
    body = re.search(r"<body[^>]*>", dom.stdout)
    assert body is not None
    n_episodes = Store(report_store).count("rep")
    assert 'data-figures-rendered="4"' in body.group(0), body.group(0)  # 2 bar charts + 2 heatmaps drawn
    assert f'data-episodes="{n_episodes}"' in body.group(0)
    assert "wall_lamp · troubleshooting fault Cord · run 0 · <b>greedy+hcm</b>" in dom.stdout
    assert f"{n_episodes} shown" in dom.stdout  # the filter script ran
    assert "<th>decision log</th>" in dom.stdout

    shot = tmp_path / "report.png"
    proc = _run(browser, tmp_path, "--window-size=1280,2000", "--hide-scrollbars", f"--screenshot={shot}", url)
    assert proc.returncode == 0 and shot.exists(), proc.stderr[-2000:]
    image = mpimg.imread(shot)
    assert image.shape[:2] == (2000, 1280)
    assert image[..., :3].std() > 0.05  # not a blank page

    # one episode's decision log, opened through the URL and rendered as a table of steps
    key = "wall_lamp/troubleshooting/Cord/0/greedy+hcm"
    opened = _run(browser, tmp_path, "--dump-dom", f"{url}#episode={key}")
    assert f'data-opened="{key}"' in opened.stdout
    tag = re.search(rf'<details[^>]*data-key="{re.escape(key)}"[^>]*>', opened.stdout)
    assert tag is not None and re.search(r"\sopen(=|\s|>)", tag.group(0)), tag
    log_shot = tmp_path / "decision-log.png"
    proc = _run(browser, tmp_path, "--window-size=1280,900", f"--screenshot={log_shot}", f"{url}#episode={key}")
    assert proc.returncode == 0 and log_shot.exists()


def test_decision_log_shows_each_step(report_store: Path, tmp_path: Path) -> None:
    result = build_report(report_store, tmp_path / "out", max_log_episodes=10)
    html = result.html.read_text(encoding="utf-8")
    assert html.count('<details class="episode"') == 10
    assert "run 0 of each cell, cut at --max-log-episodes" in html
    block = html.split('<details class="episode"')[1]
    assert "<th>final action</th>" in block and "belief" in block


#: Appended to a copy of the page: the document's width once it has rendered, on <body>, for --dump-dom.
WIDTH_PROBE = ("<script>window.addEventListener('load',()=>{document.body.dataset.documentWidth=String("
               "Math.max(document.documentElement.scrollWidth,document.body.scrollWidth))});</script></body>")


@pytest.mark.parametrize("store", ["report_store", "llm_store"])
def test_no_horizontal_overflow_in_a_1280_px_window(store: str, request: pytest.FixtureRequest, tmp_path: Path) -> None:
    """The failure table, the decision log, the provenance scroll in their own boxes: the page is never wider
    than the window (main had 1,604 px for the LLM store's failure table and decision log)."""
    browser = _chromium()
    result = build_report(request.getfixturevalue(store), tmp_path / "out")
    page = result.html.read_text(encoding="utf-8")
    probe = tmp_path / "out" / "probe.html"
    probe.write_text(page.replace("</body>", WIDTH_PROBE), encoding="utf-8")
    dom = _run(browser, tmp_path, "--window-size=1280,800", "--hide-scrollbars", "--dump-dom", probe.resolve().as_uri())
    width = re.search(r'data-document-width="(\d+)"', dom.stdout)
    assert width is not None, dom.stderr[-2000:]
    assert int(width.group(1)) <= 1280
