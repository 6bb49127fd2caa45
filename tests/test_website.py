"""The website: the real ``jupyter-book build`` (warnings are errors), nothing secret in it, and
the pages as a reader sees them in headless Chromium (maths typeset, figures shown, exercise
notebooks offered for download). Screenshots are kept in test-artifacts/."""

from __future__ import annotations

import functools
import html
import http.server
import json
import re
import shutil
import subprocess
import threading
import time
from pathlib import Path

import nbformat
import pytest
from conftest import assignments, make_workspace

from rl101.instructor.pipeline import MARKERS, build_book, check_site_secrets, visible_text

pytestmark = pytest.mark.xdist_group("book")

CHAPTERS = [a for a in assignments()]


@pytest.fixture(scope="module")
def site(tmp_path_factory, artifacts):
    root = make_workspace(tmp_path_factory.mktemp("book"))
    t0 = time.perf_counter()
    html = build_book(root, quiet=True)
    clean = time.perf_counter() - t0
    t0 = time.perf_counter()
    build_book(root, quiet=True)
    cached = time.perf_counter() - t0
    (artifacts / "book-build-times.txt").write_text(
        f"clean build: {clean:.1f} s\ncached rebuild: {cached:.1f} s\n")
    return {"root": root, "html": html, "clean": clean, "cached": cached}


def test_book_builds_with_every_chapter(site):
    html = site["html"]
    assert (html / "index.html").exists()
    for a in CHAPTERS:
        assert (html / "book" / f"{a}.html").exists(), f"no chapter page for {a}"
        assert (html / "book" / "exercises" / f"{a}.html").exists(), f"no exercise page for {a}"
    assert (html / "book" / "instructor-guide.html").exists()


def test_no_secret_in_the_site(site):
    assert check_site_secrets(site["root"]) == []
    # belt and braces: the markers themselves, anywhere (HTML, search index, downloads)
    for path in site["html"].rglob("*"):
        if path.is_file() and path.suffix in {".html", ".js", ".ipynb", ".txt", ".md", ".json"}:
            text = path.read_text(errors="ignore")
            for m in MARKERS:
                assert m not in text, f"{path.relative_to(site['html'])} contains {m}"
    assert not list(site["html"].rglob("_sources")), "page sources must not be published"


def test_exercise_notebooks_are_downloadable_student_versions(site):
    html = site["html"]
    for a in CHAPTERS:
        page = (html / "book" / f"{a}.html").read_text()
        links = re.findall(r'href="([^"]*\.ipynb)"', page)
        targets = [(html / "book" / link).resolve() for link in links if "exercises" in link
                   or a in link]
        assert any(t.exists() and t.name == f"{a}.ipynb" for t in targets), (a, links)
        nb = nbformat.read(next(t for t in targets if t.exists() and t.name == f"{a}.ipynb"), 4)
        text = "\n".join(c.source for c in nb.cells)
        assert "YOUR CODE HERE" in text and "BEGIN SOLUTION" not in text


def _chromium() -> str | None:
    return shutil.which("chromium") or shutil.which("chromium-browser")


#: Injected into a page served with ``?probe``: once MathJax has typeset the page, it measures
#: what a reader sees and writes it, as JSON, into ``<pre id="rl101-probe">`` for --dump-dom.
#: A display equation is fine when it fits the text column, or when it is wider and a box
#: inside the column scrolls it with a scrollbar that is always drawn: one that takes layout
#: space and is styled (``::-webkit-scrollbar``), because Chromium and Safari on macOS and
#: phones otherwise draw overlay scrollbars, invisible until one scrolls, and the formula
#: looks cut off at the column's edge.
PROBE = r"""<script>
window.addEventListener("load", function () {
  function scrolls(el) {
    var o = getComputedStyle(el).overflowX;
    return o === "auto" || o === "scroll";
  }
  function visible(el) {
    var r = el.getBoundingClientRect();
    return el.offsetParent !== null && r.width > 0 && r.height > 0;
  }
  function measure() {
    var out = {equations: [], headings: [], search: 0};
    var col = document.querySelector("article.bd-article") || document.querySelector("main");
    var right = col.getBoundingClientRect().right;
    document.querySelectorAll('mjx-container[display="true"]').forEach(function (el) {
      var rect = el.getBoundingClientRect();
      var content = rect.left + el.scrollWidth;
      var scroller = null, wider = false;
      for (var e = el; e && e !== col; e = e.parentElement) {
        if (e.scrollWidth > e.clientWidth + 1) {
          wider = true;
          if (scrolls(e)) { scroller = e; break; }
        }
      }
      var ok, bar = null;
      if (scroller) {
        var s = getComputedStyle(scroller);
        var space = scroller.offsetHeight - scroller.clientHeight
                    - parseFloat(s.borderTopWidth) - parseFloat(s.borderBottomWidth);
        var styled = getComputedStyle(scroller, "::-webkit-scrollbar").height;
        bar = {space: space, styled: styled};
        ok = scroller.getBoundingClientRect().right <= right + 1 && space > 0
             && styled !== "auto" && styled !== "";
      } else {
        ok = !wider && content <= right + 1;
      }
      out.equations.push({ok: ok, content: Math.round(content), column: Math.round(right),
                          scrollbar: bar, tex: (el.textContent || "").slice(0, 60)});
    });
    document.querySelectorAll("h1, h2, h3, h4").forEach(function (h) {
      out.headings.push(h.textContent.replace(/[#\u00b6]\s*$/, "").trim());
    });
    document.querySelectorAll(".search-button, .search-button-field, form.bd-search")
      .forEach(function (el) {
        if (visible(el) && !el.closest(".search-button__wrapper")) { out.search += 1; }
      });
    var pre = document.createElement("pre");
    pre.id = "rl101-probe";
    pre.textContent = JSON.stringify(out);
    document.body.appendChild(pre);
  }
  var ready = (window.MathJax && MathJax.startup && MathJax.startup.promise) || Promise.resolve();
  ready.then(function () { setTimeout(measure, 200); });
});
</script>"""


@pytest.fixture(scope="module")
def server(site):
    class Quiet(http.server.SimpleHTTPRequestHandler):
        def log_message(self, *args):
            pass

        def do_GET(self):  # noqa: N802 - the http.server API
            path, _, query = self.path.partition("?")
            if "probe" not in query.split("&") or not path.endswith(".html"):
                return super().do_GET()
            file = site["html"] / path.lstrip("/")
            body = file.read_text().replace("</body>", PROBE + "</body>").encode()
            self.send_response(200)
            self.send_header("Content-Type", "text/html; charset=utf-8")
            self.send_header("Content-Length", str(len(body)))
            self.end_headers()
            self.wfile.write(body)

    httpd = http.server.ThreadingHTTPServer(
        ("127.0.0.1", 0), functools.partial(Quiet, directory=str(site["html"])))
    thread = threading.Thread(target=httpd.serve_forever, daemon=True)
    thread.start()
    yield f"http://127.0.0.1:{httpd.server_address[1]}"
    httpd.shutdown()


def _chrome(args: list[str], tmp: Path, *, hide_scrollbars: bool = True
            ) -> subprocess.CompletedProcess:
    exe = _chromium()
    if exe is None:
        pytest.skip("chromium is not installed (apt-get install chromium; .ci/run does)")
    base = [exe, "--headless", "--no-sandbox", "--disable-gpu", "--disable-quic",
            "--no-first-run", "--disable-background-networking", "--disable-component-update",
            "--disable-sync", *(["--hide-scrollbars"] if hide_scrollbars else []),
            f"--user-data-dir={tmp}",
            "--virtual-time-budget=15000", "--run-all-compositor-stages-before-draw"]
    return subprocess.run(base + args, capture_output=True, text=True, timeout=120)


@pytest.mark.parametrize("chapter", CHAPTERS)
def test_chapter_renders_in_a_browser(site, server, chapter, tmp_path, artifacts):
    url = f"{server}/book/{chapter}.html"
    dom = _chrome(["--dump-dom", url], tmp_path / "profile").stdout
    assert "<main" in dom or "bd-main" in dom, dom[:500]
    # MathJax ran: typeset containers exist and no raw TeX delimiters are left in the text
    assert "mjx-container" in dom, "MathJax did not typeset the page"
    text = visible_text(re.sub(r"<(script|style)[^>]*>.*?</\1>", "", dom, flags=re.S))
    assert "$$" not in text, "raw $$ left on the page"
    # figures: every image on the page exists in the build and is a real PNG/SVG
    imgs = re.findall(r'<img[^>]+src="([^"]+)"', dom)
    figures = [s for s in imgs if "_images" in s or s.startswith("data:image")]
    assert len(figures) >= 2, f"expected at least two figures, found {figures}"
    for src in figures:
        if src.startswith("data:"):
            continue
        path = (site["html"] / "book" / src).resolve()
        assert path.exists() and path.stat().st_size > 1000, src
    # the exercise notebook is offered for download
    assert re.search(rf'href="[^"]*{re.escape(chapter)}\.ipynb"', dom)
    shot = artifacts / f"screenshot-{chapter}.png"
    _chrome([f"--screenshot={shot}", "--window-size=1280,2400", url], tmp_path / "profile2")
    assert shot.exists() and shot.stat().st_size > 10_000


def test_launch_buttons_open_the_student_repository(site):
    page = (site["html"] / "book" / "exercises" / f"{CHAPTERS[0]}.html").read_text()
    launches = re.findall(r'href="(https://(?:mybinder\.org|colab\.research\.google\.com)[^"]+)"',
                          page)
    assert launches, "no launch buttons on the exercise page"
    for link in launches:
        assert "rl101-student" in link and f"book/exercises/{CHAPTERS[0]}.ipynb" in link, link
        assert "course/source" not in link and "/course/" not in link


def probe(server: str, page: str, tmp: Path) -> dict:
    """What a reader sees on ``page`` at 1280 px (:data:`PROBE`), measured in Chromium."""
    dom = _chrome(["--window-size=1280,2000", "--dump-dom", f"{server}/{page}?probe"],
                  tmp, hide_scrollbars=False).stdout
    found = re.search(r'<pre id="rl101-probe">(.*?)</pre>', dom, flags=re.S)
    assert found, f"the probe did not run on {page}: {dom[:300]}"
    return json.loads(html.unescape(found.group(1)))


#: a heading whose own text starts with a number after Sphinx's section number:
#: "2.14.1. 1. The Bellman equation" (the notebook numbered it, and so did the website)
DOUBLE_NUMBER = re.compile(r"^\s*\d+(?:\.\d+)*\.?\s+\d+[a-z]?[.)]\s")

PAGES = [f"book/{a}.html" for a in CHAPTERS] + [f"book/exercises/{a}.html" for a in CHAPTERS]


@pytest.mark.parametrize("page", PAGES)
def test_page_layout_in_a_browser(site, server, page, tmp_path):
    """No heading numbered twice, no display equation cut off at the column's edge (it fits,
    or it scrolls), one search box."""
    seen = probe(server, page, tmp_path / "profile")
    twice = [h for h in seen["headings"] if DOUBLE_NUMBER.match(h)]
    assert not twice, f"{page}: headings numbered twice: {twice}"
    cut = [e for e in seen["equations"] if not e["ok"]]
    assert not cut, (f"{page}: {len(cut)} display equation(s) wider than the text column "
                     f"without an always-visible scrollbar, e.g. {cut[0]}")
    assert seen["search"] == 1, f"{page}: {seen['search']} visible search boxes, expected one"


def test_double_number_rule():
    assert DOUBLE_NUMBER.match("2.14.1. 1. The Bellman equation")
    assert DOUBLE_NUMBER.match("3.14.7. 7a. The short way")
    assert not DOUBLE_NUMBER.match("2.14.1. Exercise 1 — The Bellman equation")
    assert not DOUBLE_NUMBER.match("5.6. 21 with a dice")


def test_website_headings_number_exercises_once():
    """The pipeline renames self-numbered headings of the exercise pages (Sphinx numbers them
    too) and leaves every other line alone."""
    from rl101.instructor.pipeline import website_headings

    assert website_headings("## 1. The Bellman equation (2 points)") == \
        "## Exercise 1 — The Bellman equation (2 points)"
    assert website_headings("### 7a) The short way") == "### Exercise 7a — The short way"
    for keep in ("## Exercise 2 — Policy evaluation", "# Chapter 1 exercises", "1. a list item",
                 "## 3.5 is not a heading number", "## 2024 in review"):
        assert website_headings(keep) == keep
    assert not DOUBLE_NUMBER.match("2.14.1. " + website_headings("## 1. Title")[3:])
