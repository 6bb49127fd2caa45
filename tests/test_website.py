"""The website: the real ``jupyter-book build`` (warnings are errors), nothing secret in it, and
the pages as a reader sees them in headless Chromium (maths typeset, figures shown, exercise
notebooks offered for download). Screenshots are kept in test-artifacts/.

The student's path, click by click (issue 19): one Chromium walks every page at 1280 and
390 px (tests/browser.py): every link and button resolves (downloads to files of the site,
launch buttons to notebooks of the student bundle that ``rl101 bundle`` writes), no
unrendered TeX, no page that scrolls sideways and nothing cut off, axe-core finds no serious
or critical violation; each chapter's first screen at both widths is kept in
test-artifacts/screens/."""

from __future__ import annotations

import json
import re
import shutil
import subprocess
import time
from pathlib import Path

import browser
import nbformat
import pytest
from conftest import ROOT as ROOT_DIR
from conftest import assignments, make_workspace

from rl101.instructor.chapters import CHAPTERS as REGISTRY
from rl101.instructor.pipeline import (
    EXPLORE_DIR,
    MARKERS,
    build_book,
    check_site_secrets,
    release_tag,
    student_repository,
    visible_text,
    write_bundle,
)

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
        f"clean build: {clean:.1f} s\ncached rebuild: {cached:.1f} s\n"
        + "".join(f"{page}: executed in {sec:.1f} s\n" for page, sec in page_seconds(root)))
    return {"root": root, "html": html, "clean": clean, "cached": cached}


def page_seconds(root) -> list[tuple[str, float]]:
    """(page, seconds its code took at build), from jupyter-cache's records (the wall-clock
    time of the kernel, which a loaded machine inflates: a record, not a test)."""
    from jupyter_cache import get_cache

    cache = get_cache(root / "_build" / ".jupyter_cache")
    return sorted((Path(r.uri).name, float(r.data.get("execution_seconds") or 0.0))
                  for r in cache.list_cache_records())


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
        # the exercise notebook (a chapter with sliders also links its explore notebook,
        # book/explore/NN.ipynb, which has no exercise)
        targets = [(html / "book" / link).resolve() for link in links if "exercises/" in link]
        assert any(t.exists() and t.name == f"{a}.ipynb" for t in targets), (a, links)
        nb = nbformat.read(next(t for t in targets if t.exists() and t.name == f"{a}.ipynb"), 4)
        text = "\n".join(c.source for c in nb.cells)
        assert "YOUR CODE HERE" in text and "BEGIN SOLUTION" not in text


@pytest.mark.parametrize("chapter", CHAPTERS)
def test_chapter_renders_in_a_browser(site, walk, chapter):
    rec = walk[(f"book/{chapter}.html", 1280)]
    assert rec["headings"], f"{chapter}: no heading rendered"
    # MathJax ran: typeset containers exist and no raw TeX delimiters are left in the text
    assert rec["mathjax"], "MathJax did not typeset the page"
    assert not rec["rawDisplayMath"], "raw $$ left on the page"
    # figures: every image on the page exists in the build and is a real PNG/SVG
    figures = [s for s in rec["images"] if s and ("_images" in s or s.startswith("data:image"))]
    assert len(figures) >= 2, f"expected at least two figures, found {figures}"
    for src in figures:
        if src.startswith("data:"):
            continue
        path = (site["html"] / "book" / src).resolve()
        assert path.exists() and path.stat().st_size > 1000, src
    # the exercise notebook is offered for download
    assert any(link["raw"].endswith(f"{chapter}.ipynb") for link in rec["links"]), chapter


def test_launch_buttons_open_the_student_repository(site):
    page = (site["html"] / "book" / "exercises" / f"{CHAPTERS[0]}.html").read_text()
    launches = re.findall(r'href="(https://(?:mybinder\.org|colab\.research\.google\.com)[^"]+)"',
                          page)
    assert launches, "no launch buttons on the exercise page"
    for link in launches:
        assert "rl101-student" in link and f"book/exercises/{CHAPTERS[0]}.ipynb" in link, link
        assert "course/source" not in link and "/course/" not in link


#: a heading whose own text starts with a number after Sphinx's section number:
#: "2.14.1. 1. The Bellman equation" (the notebook numbered it, and so did the website)
#: or that names its chapter after the chapter's number: "8.17. Chapter 8 — Deep Q-networks"
DOUBLE_NUMBER = re.compile(r"^\s*\d+(?:\.\d+)*\.?\s+(?:\d+[a-z]?[.)]\s|Chapter\s+\d+\b)")

PAGES = [f"book/{a}.html" for a in CHAPTERS] + [f"book/exercises/{a}.html" for a in CHAPTERS]


@pytest.mark.parametrize("page", PAGES)
def test_page_layout_in_a_browser(walk, page):
    """No heading numbered twice, no display equation cut off at the column's edge (it fits,
    or it scrolls with a scrollbar that is always drawn), one search box (at 1280 px)."""
    seen = walk[(page, 1280)]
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
    assert DOUBLE_NUMBER.match("8.17. Chapter 8 — Deep Q-networks")
    assert DOUBLE_NUMBER.match("1.7. Chapter 1 exercises: Markov decision processes")
    assert not DOUBLE_NUMBER.match("8.17. Exercises: Deep Q-networks")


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


# -------------------------------------------------------------------------------------------
# the student's path, click by click (issue 19)
# -------------------------------------------------------------------------------------------
#: every page of the book: the intro, each chapter and its exercise page, the instructor guide
ALL_PAGES = (["book/intro.html"]
             + [p for a in CHAPTERS for p in (f"book/{a}.html", f"book/exercises/{a}.html")]
             + ["book/instructor-guide.html"])
WIDTHS = sorted(browser.WIDTHS, reverse=True)
#: the pages that get every phone rule of axe-core at 390 px (one of each template, and the
#: chapter with the most display maths); the others get the rules their content decides
PHONE_SAMPLE = {"book/intro.html", f"book/{CHAPTERS[0]}.html", f"book/exercises/{CHAPTERS[0]}.html",
                "book/10-actor-critic.html", "book/instructor-guide.html"}
#: alt text that is a file's path or name ("../_images/3f2a...png"), not a description
PATH_LIKE = re.compile(r"\.(png|svg|jpe?g|gif)$|_images/|^\.\.?/|^[0-9a-f]{20,}")


@pytest.fixture(scope="module")
def student_bundle(site, tmp_path_factory):
    """The student bundle ``rl101 bundle`` writes from the same workspace as the site."""
    return write_bundle(tmp_path_factory.mktemp("student") / "rl101-student", root=site["root"])


@pytest.fixture(scope="module")
def walk(site, student_bundle, artifacts):
    """Every page at both widths in one Chromium (tests/browser.py); first screens of the
    chapters kept as artefacts, the numbers in test-artifacts/site-walk.json."""
    if browser.chromium() is None:
        pytest.skip("chromium is not installed (apt-get install chromium; .ci/run does)")
    shots = artifacts / "screens"
    shots.mkdir(exist_ok=True)
    t0 = time.perf_counter()
    results = browser.walk_site(site["html"], ALL_PAGES, shots=shots,
                                shot_pages={f"book/{a}.html" for a in CHAPTERS},
                                phone_sample=PHONE_SAMPLE)
    numbers = browser.summary(results, site["html"], student_bundle)
    numbers["seconds"] = round(time.perf_counter() - t0, 1)
    (artifacts / "site-walk.json").write_text(json.dumps(numbers, indent=1))
    return results


@pytest.mark.parametrize("width", WIDTHS)
@pytest.mark.parametrize("page", ALL_PAGES)
def test_student_path(site, walk, student_bundle, page, width):
    rec = walk[(page, width)]
    broken = browser.check_links(rec, site["html"], bundle=student_bundle)
    assert not broken, f"{page} at {width} px: links that do not resolve: {broken}"
    assert not rec["tex"], f"{page} at {width} px: unrendered TeX: {rec['tex'][:3]}"
    assert rec["scrollWidth"] <= width + 1, (
        f"{page} at {width} px: the page scrolls sideways ({rec['scrollWidth']} px wide): "
        f"{rec['overflow'][:3]}")
    assert not rec["overflow"], f"{page} at {width} px: content past the column: " \
        f"{rec['overflow'][:3]}"
    assert not rec["cut"], f"{page} at {width} px: content hidden at the right: {rec['cut'][:3]}"
    for fig in rec["figures"]:
        assert fig["alt"] and not PATH_LIKE.search(fig["alt"]), fig
        # a tap opens the full-size figure (multi-panel figures are small on a phone)
        assert fig["link"] and fig["link"].split("?")[0].endswith((".png", ".svg", ".jpg")), fig
    bad = browser.serious(rec)
    assert not bad, f"{page} at {width} px: axe-core: " + "; ".join(
        f"{v['id']} ({v['impact']}, {v['nodes']}): {v['help']} e.g. {v['targets'][:1]}"
        for v in bad)


def test_chapter_first_screens_are_kept(walk, artifacts):
    for a in CHAPTERS:
        for width in WIDTHS:
            shot = artifacts / "screens" / f"book-{a}-{width}px.png"
            assert shot.exists() and shot.stat().st_size > 10_000, shot


def _header_links(rec) -> list[str]:
    return [link["href"] for link in rec["links"] if link["header"]]


def test_every_page_offers_its_notebooks(site, walk, student_bundle):
    """Exercise pages link their notebook; chapter pages their explore notebook (where the
    page has sliders) and their exercise notebook; each download is the bundle's file."""
    html = site["html"]
    for c in REGISTRY:
        ex = walk[(f"book/exercises/{c.slug}.html", 1280)]
        wanted = f"book/exercises/{c.slug}.ipynb"
        assert any(h.endswith("/" + wanted) for h in _header_links(ex)), _header_links(ex)
        assert (html / wanted).read_bytes() == (student_bundle / wanted).read_bytes()
        page = walk[(f"book/{c.slug}.html", 1280)]
        heads = _header_links(page)
        assert any(h.endswith("/" + wanted) for h in heads), heads
        explore = f"{EXPLORE_DIR}/{c.slug}.ipynb"
        if (student_bundle / explore).exists():
            assert any(h.endswith("/" + explore) for h in heads), heads
            assert (html / explore).read_bytes() == (student_bundle / explore).read_bytes()
    for page in ("book/intro.html", "book/instructor-guide.html"):
        launches = [h for h in _header_links(walk[(page, 1280)]) if browser.bundle_path(h)]
        assert not [h for h in launches if "colab" in h or "binder" in h], launches


def test_launch_buttons_open_notebooks_of_the_bundle(walk, student_bundle):
    for c in REGISTRY:
        for page, want in ((f"book/exercises/{c.slug}.html", f"book/exercises/{c.slug}.ipynb"),
                           (f"book/{c.slug}.html", None)):
            opened = {browser.bundle_path(h) for h in _header_links(walk[(page, 1280)])
                      if "colab" in h or "mybinder" in h}
            assert opened, f"{page}: no launch button"
            for path in opened:
                assert path.endswith(".ipynb") and (student_bundle / path).is_file(), (page, path)
            if want:
                assert opened == {want}, (page, opened)


def test_explore_widgets_ship_in_the_bundle(student_bundle):
    """Every page that says "sliders" has an explore notebook in the bundle; it holds the
    page's widget cells, and every name they read is defined by an earlier cell."""
    from rl101.instructor.pipeline import _names

    for c in REGISTRY:
        page = (ROOT_DIR / c.page).read_text()
        path = student_bundle / EXPLORE_DIR / f"{c.slug}.ipynb"
        has_widgets = "ipywidgets" in page or "widgets.grid_explorer" in page
        assert path.exists() == has_widgets, (c.slug, has_widgets)
        if not has_widgets:
            continue
        nb = nbformat.read(path, 4)
        code = [cell.source for cell in nb.cells if cell.cell_type == "code"]
        assert any("widgets" in s for s in code)
        assert "Run the next cell in Jupyter" not in page
        defined: set[str] = set()
        for src in code[1:]:  # after the Colab cell
            d, used = _names(src)
            assert not used - defined, (c.slug, sorted(used - defined), src[:200])
            defined |= d


def test_colab_cell_is_hidden_on_the_site_and_pinned(site, student_bundle):
    tag = (student_bundle / "RELEASE").read_text().strip()
    assert tag == release_tag(site["root"])
    url = student_repository(site["root"])
    for a in CHAPTERS:
        page = (site["html"] / "book" / "exercises" / f"{a}.html").read_text()
        assert "On Google Colab: install" not in page, f"{a}: the Colab cell shows on the page"
        for nb_path in (site["html"] / "book" / "exercises" / f"{a}.ipynb",
                        student_bundle / "book" / "exercises" / f"{a}.ipynb"):
            first = nbformat.read(nb_path, 4).cells[0]
            assert f'"rl101 @ git+{url}@{tag}"' in first.source, nb_path


def test_bundle_has_licence_release_tag_and_website_link(student_bundle):
    assert "MIT License" in (student_bundle / "LICENSE").read_text()
    readme = (student_bundle / "README.md").read_text()
    assert "https://rl101-course.github.io/rl101/" in readme
    tag = (student_bundle / "RELEASE").read_text().strip()
    if shutil.which("git"):
        tags = subprocess.run(["git", "tag", "--points-at", "HEAD"], cwd=student_bundle,
                              capture_output=True, text=True, check=True).stdout.split()
        assert tags == [tag]


def test_no_unrendered_tex_in_search_snippets(walk):
    snippets = walk["search"]
    assert snippets, "the search page found nothing for 'policy gradient'"
    raw = [s for s in snippets if re.search(r"\\\(|\\\)|\\[a-zA-Z]+", s)]
    assert not raw, raw[:3]


def test_intro_chapter_table_comes_from_the_registry(site):
    page = (site["html"] / "book" / "intro.html").read_text()
    assert "not yet online" not in page
    table = re.search(r'<div class="rl101-chapters[^"]*">(.*?)</table>', page, flags=re.S)
    assert table, "no chapter table (the rl101-chapters directive) on the intro"
    rows = re.findall(r"<tr[^>]*>(.*?)</tr>", table.group(1), flags=re.S)[1:]
    assert len(rows) == len(REGISTRY)
    for row, c in zip(rows, REGISTRY, strict=True):
        assert f'href="{c.slug}.html"' in row, (c.slug, row[:200])
        assert c.title.split()[0] in visible_text(row), (c.title, visible_text(row))
    md = (ROOT_DIR / "book" / "intro.md").read_text()
    assert "{rl101-chapters}" in md and "| 8 | {doc}" not in md


def test_figures_have_descriptive_alt_text(site):
    for a in CHAPTERS:
        page = (site["html"] / "book" / f"{a}.html").read_text()
        for alt in re.findall(r'<img[^>]+alt="([^"]*)"', page):
            assert alt and not PATH_LIKE.search(alt), (a, alt)


def test_pages_load_no_icon_font_script(site):
    """The theme's Font Awesome script (1.5 MB of every icon) is replaced by the site's
    icons as inline SVG."""
    script = site["html"] / "_static" / "scripts" / "fontawesome.js"
    assert script.stat().st_size < 60_000, script.stat().st_size
