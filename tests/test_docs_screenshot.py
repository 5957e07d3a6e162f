"""The built site as a browser shows it: two API pages rendered by headless Chromium.

The site is built with ``mkdocs build --strict`` and served on 127.0.0.1 by a thread; Debian's
Chromium takes a screenshot of each page and dumps its rendered DOM. The math must be MathML
(no raw ``\\frac`` or ``\\sqrt`` in the text a reader sees, that is outside ``<math>``), and the
screenshot a real picture of the window. About 45 s on a shared 2-core machine (measured): one
build, one browser run per page (it takes the screenshot and dumps the DOM).
"""

from __future__ import annotations

import functools
import http.server
import os
import shutil
import subprocess
import sys
import threading
from collections.abc import Iterator
from html.parser import HTMLParser
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[1]
CHROMIUM = shutil.which("chromium") or "/usr/bin/chromium"
WINDOW = (1280, 2000)  # width, height in CSS pixels (and in screenshot pixels: scale 1)
BROWSER_TIMEOUT = 60.0  # s, one browser run; only stops a hung browser
# the pages and a formula each shows: the test is void unless the LaTeX is there to hide
PAGES = {"api/model/": "\\frac", "api/control/": "\\sqrt"}
RAW = ("\\frac", "\\sqrt", ".. math::")

pytestmark = pytest.mark.skipif(
    not os.access(CHROMIUM, os.X_OK),
    reason="headless Chromium not installed (Debian package chromium; .ci/run installs it "
           "when run as root)")


class _VisibleText(HTMLParser):
    """The text of a DOM outside ``<math>`` (and ``<script>``/``<style>``), and the LaTeX
    of the math's ``<annotation>`` elements."""

    HIDDEN = frozenset({"math", "script", "style"})

    def __init__(self) -> None:
        super().__init__()
        self.visible: list[str] = []
        self.annotations: list[str] = []
        self.maths = 0
        self._hidden: list[str] = []
        self._in_annotation = False

    def handle_starttag(self, tag: str, attrs: list[tuple[str, str | None]]) -> None:
        if tag in self.HIDDEN:
            self._hidden.append(tag)
            self.maths += tag == "math"
        self._in_annotation = tag == "annotation"

    def handle_endtag(self, tag: str) -> None:
        if self._hidden and self._hidden[-1] == tag:
            self._hidden.pop()
        if tag == "annotation":
            self._in_annotation = False

    def handle_data(self, data: str) -> None:
        if self._in_annotation:
            self.annotations.append(data)
        elif not self._hidden:
            self.visible.append(data)


@pytest.fixture(scope="module")
def site(tmp_path_factory: pytest.TempPathFactory) -> Iterator[str]:
    """The site built strict and served on loopback; yields its base URL."""
    folder = tmp_path_factory.mktemp("site")
    build = subprocess.run(
        [sys.executable, "-m", "mkdocs", "build", "--strict", "--quiet", "--config-file",
         str(ROOT / "mkdocs.yml"), "--site-dir", str(folder)],
        cwd=folder, env={**os.environ, "NO_MKDOCS_2_WARNING": "1"}, capture_output=True,
        text=True, timeout=300, check=False)
    assert build.returncode == 0, build.stdout + build.stderr
    handler = functools.partial(_QuietHandler, directory=str(folder))
    server = http.server.ThreadingHTTPServer(("127.0.0.1", 0), handler)
    thread = threading.Thread(target=server.serve_forever, daemon=True)
    thread.start()
    try:
        yield f"http://127.0.0.1:{server.server_address[1]}/"
    finally:
        server.shutdown()
        server.server_close()
        thread.join(timeout=10)


class _QuietHandler(http.server.SimpleHTTPRequestHandler):
    def log_message(self, format: str, *args: object) -> None:
        pass


def _chromium(profile: Path, *arguments: str) -> subprocess.CompletedProcess[str]:
    profile.mkdir()
    return subprocess.run(
        [CHROMIUM, "--headless", "--no-sandbox", "--disable-gpu", "--disable-quic",
         "--no-first-run", "--disable-background-networking", "--disable-component-update",
         "--disable-sync", f"--user-data-dir={profile}", "--hide-scrollbars",
         f"--window-size={WINDOW[0]},{WINDOW[1]}", *arguments],
        capture_output=True, text=True, timeout=BROWSER_TIMEOUT, check=False)


@pytest.fixture(scope="module", params=list(PAGES))
def rendered(request: pytest.FixtureRequest, site: str,
             tmp_path_factory: pytest.TempPathFactory) -> tuple[str, str, Path]:
    """(page, rendered DOM, screenshot) of one page: one browser run takes both."""
    page = request.param
    folder = tmp_path_factory.mktemp("browser")
    shot = folder / "page.png"
    run = _chromium(folder / "profile", f"--screenshot={shot}", "--dump-dom", site + page)
    assert run.returncode == 0 and shot.is_file(), run.stderr[-2000:]
    return page, run.stdout, shot


def test_api_page_shows_math_as_mathml(rendered: tuple[str, str, Path]) -> None:
    page, html, _ = rendered
    dom = _VisibleText()
    dom.feed(html)
    visible = "".join(dom.visible)
    assert "rlmpc" in visible  # the page itself, not an error page
    assert dom.maths >= 1
    assert any(PAGES[page] in tex for tex in dom.annotations)  # the formula is on the page...
    for raw in RAW:  # ...and the reader sees none of its LaTeX
        assert raw not in visible, (page, raw)


def test_api_page_screenshot_is_a_picture_of_the_window(rendered: tuple[str, str, Path]
                                                        ) -> None:
    from matplotlib.image import imread

    image = imread(rendered[2])
    assert image.shape[:2] == (WINDOW[1], WINDOW[0])
    grey = image[..., :3].mean(axis=2)
    assert grey.std() > 0.05  # not one colour: text, code and the header on a white page
    assert np.mean(grey < 0.5) > 0.01  # dark ink on at least 1 % of the window
