"""``rl101 book`` with nothing changed skips the jupyter-book build (issue 7 item 6), and any
change to what the site is built from (a page, the table of contents, the configuration, a
release notebook, a chapter's source notebook) builds it again.

jupyter-book itself is replaced by a recorder here (the real build is tests/test_website.py's,
which builds twice: clean, then with nothing changed); the rest of ``build_book`` is real,
``generate_assignment`` included.
"""

from __future__ import annotations

import subprocess
import time

import nbformat
import pytest
from conftest import make_workspace

from rl101.instructor import pipeline

pytestmark = pytest.mark.xdist_group("book-cache")


@pytest.fixture()
def book(tmp_path, monkeypatch):
    root = make_workspace(tmp_path / "ws")
    calls = []
    real_run = subprocess.run

    def fake_run(cmd, *args, **kwargs):
        if any("jupyter" in str(c) for c in cmd[:3]) and "build" in cmd:
            calls.append(cmd)
            index = root / "_build" / "html" / "index.html"
            index.parent.mkdir(parents=True, exist_ok=True)
            index.write_text("<html>built</html>")
            return subprocess.CompletedProcess(cmd, 0, "", "")
        return real_run(cmd, *args, **kwargs)

    monkeypatch.setattr(pipeline.subprocess, "run", fake_run)
    return root, calls


def _build(root):
    pipeline.build_book(root, quiet=True)


def test_nothing_changed_skips_the_build_and_any_change_rebuilds(book, monkeypatch):
    root, calls = book
    _build(root)
    assert len(calls) == 1
    assert pipeline.book_is_current(root)
    t0 = time.perf_counter()
    _build(root)  # nothing changed
    assert len(calls) == 1, "an unchanged book was built again"
    assert time.perf_counter() - t0 < 15

    page = next((root / "book").glob("0*.md"))
    page.write_text(page.read_text() + "\nOne more sentence.\n")
    _build(root)
    assert len(calls) == 2, "a changed page did not rebuild the site"
    _build(root)
    assert len(calls) == 2

    toc = root / "_toc.yml"
    toc.write_text(toc.read_text() + "\n# a comment\n")
    _build(root)
    assert len(calls) == 3, "a changed table of contents did not rebuild the site"

    # a chapter's notebook: its release (book/exercises/) changes, so the site is rebuilt
    a = pipeline.assignments(root)[0]
    src = root / "course" / "source" / a / f"{a}.ipynb"
    nb = nbformat.read(src, 4)
    nb.cells.append(nbformat.v4.new_markdown_cell("A new remark for the students."))
    nbformat.write(nb, src)
    _build(root)
    assert len(calls) == 4, "a changed exercise notebook did not rebuild the site"
    assert "A new remark for the students." in (root / "book" / "exercises"
                                                 / f"{a}.ipynb").read_text()
    _build(root)
    assert len(calls) == 4

    # a failed build is not taken as current
    page.write_text(page.read_text() + "\nA sentence that breaks the build.\n")
    monkeypatch.setattr(pipeline.subprocess, "run",
                        lambda cmd, *a, **k: subprocess.CompletedProcess(cmd, 1, "", "boom"))
    with pytest.raises(RuntimeError, match="jupyter-book build failed"):
        _build(root)
    assert not pipeline.book_is_current(root)


def test_the_key_covers_the_rl101_sources(monkeypatch, tmp_path):
    """The pages execute rl101: a change to its code changes the key."""
    root = make_workspace(tmp_path / "ws")
    pkg = tmp_path / "pkg" / "rl101"
    pkg.mkdir(parents=True)
    (pkg / "dp.py").write_text("X = 1\n")
    monkeypatch.setattr(pipeline, "package_dir", lambda: pkg)
    before = pipeline.book_key(root)
    (pkg / "dp.py").write_text("X = 2\n")
    assert pipeline.book_key(root) != before
