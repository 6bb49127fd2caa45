"""The course pipeline: student notebooks from the instructor's sources, the website, the bundle.

``rl101 book`` = :func:`build_book`: the table of contents checked against the chapter
registry (:mod:`rl101.instructor.chapters`), ``nbgrader generate_assignment`` for every chapter
whose source changed since its last release (:func:`generate_release`), the release notebooks
copied to ``book/exercises/`` (pages and downloads of the website), ``jupyter-book build -W
--keep-going`` into ``_build/html``, then :func:`check_site_secrets` greps the result for any
solution or hidden-test line.

``rl101 bundle DIR`` = :func:`write_bundle`: the public student repository (release notebooks at
the same paths as on the website, the ``rl101`` package they import, install files), with
nothing from ``course/source``.
"""

from __future__ import annotations

import hashlib
import html
import json
import os
import re
import shutil
import subprocess
import sys
import time
from pathlib import Path

import nbformat

from rl101.instructor.chapters import CHAPTERS, check_toc

SOLUTION_BEGIN, SOLUTION_END = "### BEGIN SOLUTION", "### END SOLUTION"
MARKERS = ("BEGIN SOLUTION", "END SOLUTION", "BEGIN HIDDEN TESTS", "END HIDDEN TESTS")


def repo_root(start: Path | None = None) -> Path:
    """The checkout root: the nearest parent holding ``_config.yml`` and ``course/``."""
    here = (start or Path.cwd()).resolve()
    for p in [here, *here.parents]:
        if (p / "_config.yml").exists() and (p / "course").is_dir():
            return p
    pkg = Path(__file__).resolve().parents[2]
    if (pkg / "_config.yml").exists():
        return pkg
    raise SystemExit("rl101: run this inside an rl101 checkout (no _config.yml and course/ "
                     f"found above {here})")


def assignments(root: Path) -> list[str]:
    """Chapter assignment names (``NN-slug``) of the chapter registry, in order.

    Every registered chapter must have its notebook in ``course/source``.
    """
    missing = [c.notebook for c in CHAPTERS if not (root / c.notebook).exists()]
    if missing:
        raise SystemExit("rl101: chapters of the registry (rl101/instructor/chapters.py) "
                         f"without their notebook under {root}: {', '.join(missing)}")
    return [c.slug for c in CHAPTERS]


def tools_path(path: str | None = None) -> str:
    """``PATH`` with this interpreter's ``bin`` folder first.

    nbgrader runs ``alembic`` (and jupyter runs its kernels) from ``PATH``: with it, the
    ``rl101`` console script works when called by its full path without an activated venv.
    """
    path = os.environ.get("PATH", os.defpath) if path is None else path
    bindir = str(Path(sys.executable).parent)
    parts = [p for p in path.split(os.pathsep) if p and p != bindir]
    return os.pathsep.join([bindir, *parts])


def ensure_tools_on_path() -> None:
    """Put :func:`tools_path` into this process's environment (for in-process nbgrader calls
    such as creating a gradebook, and every subprocess started afterwards)."""
    os.environ["PATH"] = tools_path()


def nbgrader(root: Path, *args: str, check: bool = True, timeout: float | None = None,
             env: dict | None = None) -> subprocess.CompletedProcess:
    """Run an nbgrader command from ``course/`` with the course's config."""
    # ``python -m nbgrader`` after rl101.instructor is imported (see its __init__: one
    # slow optional import less per nbgrader process), and without the ``alembic`` subprocess
    # per new gradebook (rl101.instructor.fast_gradebook_creation)
    cmd = [sys.executable, "-c", "import runpy, rl101.instructor; "
           "rl101.instructor.fast_gradebook_creation(); "
           "runpy.run_module('nbgrader', run_name='__main__', alter_sys=True)", *args]
    env = dict(os.environ if env is None else env)
    env["PATH"] = tools_path(env.get("PATH", ""))
    proc = subprocess.run(cmd, cwd=root / "course", capture_output=True, text=True,
                          timeout=timeout, env=env)
    if check and proc.returncode != 0:
        raise RuntimeError(f"`nbgrader {' '.join(args)}` failed:\n{proc.stdout}\n{proc.stderr}")
    return proc


def _release_key(root: Path, name: str) -> str:
    """What a release notebook is generated from: the chapter's source folder, the course's
    nbgrader configuration, and the versions of rl101 (its nbgrader preprocessors) and nbgrader."""
    import importlib.metadata
    import importlib.util

    import rl101

    h = hashlib.sha256()
    src = root / "course" / "source" / name
    for p in sorted(src.rglob("*")):
        if p.is_file() and ".ipynb_checkpoints" not in p.parts and "__pycache__" not in p.parts:
            h.update(str(p.relative_to(src)).encode() + b"\0" + p.read_bytes() + b"\0")
    h.update((root / "course" / "nbgrader_config.py").read_bytes())
    h.update(Path(importlib.util.find_spec("rl101.instructor.nbgrader_ext").origin).read_bytes())
    h.update(f"{rl101.__version__} {importlib.metadata.version('nbgrader')}".encode())
    return h.hexdigest()


def _stamp_path(root: Path, name: str) -> Path:
    return root / "course" / "release" / f".{name}.rl101-stamp"


def _gradebook_knows(root: Path, name: str) -> bool:
    """Does the course's gradebook hold the assignment? (False when unsure.) The SQLite file is
    read directly; another database (``RL101_DB_URL``) through nbgrader's API."""
    import sqlite3

    url = os.environ.get("RL101_DB_URL")
    if url:
        try:
            from nbgrader.api import Gradebook

            with Gradebook(url) as gb:
                gb.find_assignment(name)
            return True
        except Exception:  # noqa: BLE001 - MissingEntry, or a database we cannot read
            return False
    db = root / "course" / "gradebook.db"
    if not db.exists():
        return False
    try:
        with sqlite3.connect(f"file:{db}?mode=ro", uri=True) as con:
            row = con.execute("SELECT 1 FROM assignment WHERE name = ?", (name,)).fetchone()
        return row is not None
    except sqlite3.Error:
        return False


def _release_is_current(root: Path, name: str, key: str) -> bool:
    nb = root / "course" / "release" / name / f"{name}.ipynb"
    stamp = _stamp_path(root, name)
    if not (nb.exists() and stamp.exists()):
        return False
    try:
        saved = json.loads(stamp.read_text())
    except ValueError:
        return False
    return (saved.get("key") == key
            and saved.get("release") == hashlib.sha256(nb.read_bytes()).hexdigest()
            and _gradebook_knows(root, name))


def stale_releases(root: Path, names: list[str] | None = None) -> list[str]:
    """The chapters whose release notebook :func:`generate_release` would regenerate."""
    return [n for n in names or assignments(root)
            if not _release_is_current(root, n, _release_key(root, n))]


def generate_release(root: Path, names: list[str] | None = None, *,
                     force: bool = False) -> list[Path]:
    """``nbgrader generate_assignment`` for each chapter; returns the release notebooks.

    A chapter whose release is current is skipped: a stamp next to the release records the
    hash of what it was generated from (:func:`_release_key`) and of the release notebook
    itself; any change to either, or a gradebook without the assignment, regenerates it.
    ``force=True`` regenerates every chapter.
    """
    import fcntl

    out = []
    release = root / "course" / "release"
    release.mkdir(parents=True, exist_ok=True)
    # two graders of one course started at once (one per machine into one PostgreSQL
    # gradebook) must not regenerate the same release together: nbgrader's --force deletes
    # the folder the other one is reading
    with open(release / ".rl101-release.lock", "w") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)
        for name in names or assignments(root):
            out.append(_generate_one(root, name, force))
    return out


def _generate_one(root: Path, name: str, force: bool) -> Path:
    nb = root / "course" / "release" / name / f"{name}.ipynb"
    key = _release_key(root, name)
    if force or not _release_is_current(root, name, key):
        _stamp_path(root, name).unlink(missing_ok=True)
        nbgrader(root, "generate_assignment", name, "--force", "--log-level=WARN")
        if not nb.exists():
            raise RuntimeError(f"nbgrader did not produce {nb}")
        _stamp_path(root, name).write_text(json.dumps(
            {"key": key, "release": hashlib.sha256(nb.read_bytes()).hexdigest()}))
    return nb


#: a heading that numbers itself ("## 1. The Bellman equation", "### 7a) ..."): on the website
#: Sphinx numbers the exercise page's sections too, which would read "2.14.1. 1. The ..."
_NUMBERED_HEADING = re.compile(r"^(#{1,6})[ \t]+(\d+[a-z]?)[.)][ \t]+(?=\S)", re.M)


def website_headings(source: str) -> str:
    """A markdown cell's text with self-numbered headings renamed for the website:
    ``## 2. Title`` becomes ``## Exercise 2 — Title``, as the other chapters write them, so that
    the page reads "2.14.2. Exercise 2 — Title" and not "2.14.2. 2. Title"."""
    return _NUMBERED_HEADING.sub(lambda m: f"{m.group(1)} Exercise {m.group(2)} — ", source)


#: the exercise notebook's title, "# Chapter 8 — Deep Q-networks" or "# Chapter 1 exercises:
#: Markov decision processes": Sphinx numbers the page "8.17." already, so on the website it
#: reads "Exercises: Deep Q-networks" (the bundle keeps the notebook's own title)
_CHAPTER_TITLE = re.compile(r"^#[ \t]+Chapter[ \t]+\d+[ \t]*(?:exercises[ \t]*)?[—:–-]+[ \t]*",
                            re.M | re.I)


#: a display formula written over several lines inside a list item (indented ``$$`` lines):
#: MyST's dollarmath leaves it as text there ("$V = 0\\gamma = 1$..." on chapter 3's page)
_INDENTED_DISPLAY = re.compile(r"^([ \t]+)\$\$[ \t]*\n(.*?)\n[ \t]*\$\$[ \t]*$", re.M | re.S)


def website_maths(source: str) -> str:
    """Indented multi-line ``$$`` blocks (in list items) as a block of their own: one line,
    blank lines around it (a ``$$`` block cannot interrupt a paragraph), which MyST typesets."""
    return _INDENTED_DISPLAY.sub(
        lambda m: "\n" + m.group(1) + "$$"
        + " ".join(ln.strip() for ln in m.group(2).splitlines()) + "$$\n", source)


def website_title(source: str) -> str:
    """``# Chapter 8 — Deep Q-networks`` becomes ``# Exercises: Deep Q-networks``."""
    return _CHAPTER_TITLE.sub("# Exercises: ", source, count=1)


def _is_colab_cell(cell) -> bool:
    return cell.get("metadata", {}).get("nbgrader", {}).get("grade_id") == COLAB_GRADE_ID


def _website_notebook(nb: Path, url: str | None = None, ref: str | None = None) -> bytes:
    """The bytes of a release notebook as the website shows it: self-numbered headings
    renamed (:func:`website_headings`, :func:`website_title`), the Colab cell pinned to the
    release ``ref`` (:func:`pin_colab`) and tagged ``remove-cell`` (it still runs first in
    the notebook; on the page it would be the first thing above the title)."""
    raw = nb.read_bytes()
    book = nbformat.reads(raw.decode("utf-8"), as_version=4)
    if url is not None:
        pin_colab(book, url, ref)
    first_md = True
    for cell in book.cells:
        if cell.cell_type == "markdown":
            text = website_maths(website_headings(cell.source))
            if first_md:
                text, first_md = website_title(text), False
            cell.source = text
        elif _is_colab_cell(cell):
            tags = list(cell.metadata.get("tags", []))
            if "remove-cell" not in tags:
                cell.metadata["tags"] = [*tags, "remove-cell"]
    return (nbformat.writes(book) + "\n").encode("utf-8")


def place_exercises(root: Path, releases: list[Path]) -> list[Path]:
    """Copy release notebooks to ``book/exercises/`` (generated, git-ignored) as the website
    shows them (:func:`_website_notebook`; the bundle keeps the release, Colab cell pinned).

    An unchanged notebook is left as it is (same bytes), so Sphinx sees nothing to rebuild;
    anything else in the folder is removed.
    """
    dest = root / "book" / "exercises"
    dest.mkdir(parents=True, exist_ok=True)
    url = student_repository(root)
    ref = release_tag(root, releases)
    placed = []
    for nb in releases:
        target = dest / nb.name
        data = _website_notebook(nb, url, ref)
        if not (target.is_file() and target.read_bytes() == data):
            # a fresh modification time (not the release's): Sphinx rebuilds pages by mtime
            target.write_bytes(data)
        placed.append(target)
    for extra in set(dest.iterdir()) - set(placed):
        shutil.rmtree(extra) if extra.is_dir() else extra.unlink()
    return placed


def visible_text(html_text: str) -> str:
    """Text of an HTML page with tags removed and entities decoded, so that a code line split
    into highlighted ``<span>`` tokens reads as the line again."""
    text = re.sub(r"<[^>]+>", "", html_text)
    return html.unescape(text)


def _notebook_lines(path: Path) -> set[str]:
    nb = nbformat.read(path, as_version=4)
    return {ln.strip() for cell in nb.cells for ln in cell.source.splitlines()}


def secret_lines(root: Path) -> set[str]:
    """Lines of solutions and hidden tests in ``course/source`` that must never be published.

    A line counts when it is long enough to be distinctive (20 characters or more, not a
    comment) and appears nowhere in what is public by design: the release notebooks and the
    book's own pages (``grading.assert_pristine()`` may appear in the instructor guide).
    """
    from rl101.instructor.nbgrader_ext import hidden_lines

    secrets: set[str] = set()
    public: set[str] = set()
    for name in assignments(root):
        nb = nbformat.read(root / "course" / "source" / name / f"{name}.ipynb", as_version=4)
        for cell in nb.cells:
            inside = False
            for line in cell.source.splitlines():
                if SOLUTION_BEGIN in line:
                    inside = True
                elif SOLUTION_END in line:
                    inside = False
                elif inside:
                    secrets.add(line.strip())
            secrets |= {ln.strip() for ln in hidden_lines(cell.source)}
        rel = root / "course" / "release" / name / f"{name}.ipynb"
        if rel.exists():
            public |= _notebook_lines(rel)
    for page in (root / "book").rglob("*.md"):
        public |= {ln.strip() for ln in page.read_text().splitlines()}
    return {s for s in secrets - public if len(s) >= 20 and not s.startswith("#")}


def _published_lines(path: Path) -> set[str]:
    raw = path.read_text(errors="ignore")
    if path.suffix == ".ipynb":
        try:
            return _notebook_lines(path)
        except Exception:  # noqa: BLE001 - not a notebook: fall back to text
            pass
    text = visible_text(raw) if path.suffix in {".html", ".htm"} else raw
    lines = {ln.strip() for ln in text.splitlines()}
    if path.suffix in {".html", ".htm"}:
        lines |= {ln.strip() for ln in raw.splitlines()}
    return lines


def check_site_secrets(root: Path, site: Path | None = None) -> list[str]:
    """Every published file that contains a marker or a secret line (empty list = clean).

    Markers are searched as substrings anywhere (HTML, search index, downloads); secret lines
    of solutions and hidden tests as whole lines of the visible text.
    """
    site = site or root / "_build" / "html"
    secrets = secret_lines(root)
    leaks = []
    binary = {".png", ".jpg", ".svg", ".woff", ".woff2", ".ttf", ".eot", ".ico", ".gif"}
    for path in site.rglob("*"):
        if not path.is_file() or path.suffix in binary or "_static/mathjax" in str(path):
            continue
        rel = path.relative_to(site)
        raw = path.read_text(errors="ignore")
        for m in MARKERS:
            if m in raw:
                leaks.append(f"{rel}: contains marker {m!r}")
        found = secrets & _published_lines(path)
        if found:
            leaks.append(f"{rel}: contains secret line {sorted(found)[0][:60]!r}")
    return leaks


#: what ``rl101 book`` skipped the build for, next to the site it describes
BOOK_STAMP = ".rl101-book-key"
#: folders of the checkout that are never read by the website build
_NOT_BOOK = {"_build", ".git", ".venv", "course", "tests", "test-artifacts", ".pytest_cache",
             ".ruff_cache", ".hypothesis", ".ci", "__pycache__", ".ipynb_checkpoints",
             "rl101.egg-info", "rl101"}


def book_key(root: Path) -> str:
    """Hash of everything the website is built from, to tell "nothing changed" for sure.

    The bytes of every file of the book root that Sphinx may read (``_config.yml``,
    ``_toc.yml``, the pages and their images, ``book/exercises/`` = the placed release
    notebooks), of the ``rl101`` package the pages execute (its Python files), of the
    notebooks in ``course/source`` (the secret check greps the site for their lines), and the
    versions of jupyter-book, Sphinx and the other packages that build it.
    """
    import importlib.metadata

    h = hashlib.sha256()

    def add(path: Path, base: Path) -> None:
        h.update(str(path.relative_to(base)).encode() + b"\0" + path.read_bytes() + b"\0")

    for dirpath, dirnames, filenames in os.walk(root):
        here = Path(dirpath)
        dirnames[:] = sorted(d for d in dirnames
                             if not (d in _NOT_BOOK or (here == root and d.startswith("."))))
        for name in sorted(filenames):
            if here != root or not name.startswith("."):
                add(here / name, root)
    h.update(b"-- package --")
    for path in sorted(package_dir().rglob("*.py")):
        if "__pycache__" not in path.parts:
            add(path, package_dir())
    h.update(b"-- sources --")
    for path in sorted((root / "course" / "source").rglob("*.ipynb")):
        if ".ipynb_checkpoints" not in path.parts:
            add(path, root)
    for dist in ("jupyter-book", "sphinx", "myst-nb", "sphinx-book-theme", "nbformat"):
        try:
            h.update(f"{dist} {importlib.metadata.version(dist)}".encode())
        except importlib.metadata.PackageNotFoundError:
            pass
    return h.hexdigest()


def book_is_current(root: Path, key: str | None = None) -> bool:
    """Whether ``_build/html`` was built (and checked for secrets) from exactly what is there
    now (:func:`book_key`)."""
    stamp = root / "_build" / BOOK_STAMP
    if not ((root / "_build" / "html" / "index.html").is_file() and stamp.is_file()):
        return False
    return stamp.read_text() == (key or book_key(root))


def build_book(root: Path | None = None, *, clean: bool = False, quiet: bool = False) -> Path:
    """Generate student notebooks, place them, build the website with warnings as errors.

    With nothing changed since the last successful build (:func:`book_is_current`: the same
    pages, configuration, release notebooks, ``rl101`` sources and tool versions), the
    jupyter-book build and the secret check are skipped: the site is what they would produce.
    """
    root = root or repo_root()
    t0 = time.perf_counter()
    check_toc(root)
    regenerated = len(assignments(root)) if clean else len(stale_releases(root))
    releases = generate_release(root, force=clean)
    t_release = time.perf_counter() - t0
    place_exercises(root, releases)
    if clean and (root / "_build").exists():
        shutil.rmtree(root / "_build")
    key = book_key(root)
    if not clean and book_is_current(root, key):
        if not quiet:
            print(f"rl101 book: {root / '_build' / 'html'} is up to date (nothing changed since "
                  f"its last build; releases {t_release:.1f} s, {regenerated} of "
                  f"{len(releases)} regenerated; checked in {time.perf_counter() - t0:.1f} s)")
        return root / "_build" / "html"
    (root / "_build" / BOOK_STAMP).unlink(missing_ok=True)
    cmd = [sys.executable, "-m", "jupyter_book", "build", str(root), "-W", "--keep-going"]
    jb = shutil.which("jupyter-book", path=str(Path(sys.executable).parent))
    if jb:
        cmd = [jb, "build", str(root), "-W", "--keep-going"]
    env = {**os.environ, "PYDEVD_DISABLE_FILE_VALIDATION": "1", "PATH": tools_path()}
    env.pop("MPLBACKEND", None)  # the kernels' inline backend must draw the figures
    proc = subprocess.run(cmd, cwd=root, capture_output=quiet, text=True, env=env)
    if proc.returncode != 0:
        detail = (proc.stdout or "")[-4000:] + (proc.stderr or "")[-4000:] if quiet else ""
        raise RuntimeError(f"jupyter-book build failed (exit {proc.returncode})\n{detail}")
    t_book = time.perf_counter() - t0
    leaks = check_site_secrets(root)
    if leaks:
        raise RuntimeError("the built site leaks instructor material:\n  " + "\n  ".join(leaks))
    (root / "_build" / BOOK_STAMP).write_text(key)
    if not quiet:
        t = time.perf_counter() - t0
        print(f"rl101 book: built {root / '_build' / 'html'} in {t:.0f} s (releases "
              f"{t_release:.0f} s, {regenerated} of {len(releases)} regenerated; jupyter-book "
              f"{t_book - t_release:.0f} s; secret check {t - t_book:.0f} s); no secret found")
    return root / "_build" / "html"




# -------------------------------------------------------------------------------------------
# the Colab cell: the first cell of every exercise notebook
# -------------------------------------------------------------------------------------------
COLAB_GRADE_ID = "colab_install"


def student_repository(root: Path) -> str:
    """The public student repository: ``repository.url`` of ``_config.yml`` (the launch
    buttons and the Colab cell open it)."""
    import yaml

    url = (yaml.safe_load((root / "_config.yml").read_text()).get("repository") or {}).get("url")
    if not url:
        raise SystemExit("rl101: _config.yml has no repository.url (the public student repository)")
    return str(url).rstrip("/")


def colab_source(url: str, ref: str | None = None) -> str:
    """The source of the Colab cell: installs the student package on Colab, nothing elsewhere.

    ``ref`` (a tag of the student repository, :func:`release_tag`) pins the package to the
    release the notebook belongs to, so that an older notebook never gets a newer package;
    ``course/source`` holds the cell without it and the bundle and the website pin it.
    """
    spec = f"git+{url}@{ref}" if ref else f"git+{url}"
    return f'''# On Google Colab: install the course's rl101 package (elsewhere: nothing to do).
import os
import sys

if "google.colab" in sys.modules or "COLAB_RELEASE_TAG" in os.environ:
    import importlib
    import subprocess

    package = "rl101 @ {spec}"
    subprocess.run([sys.executable, "-m", "pip", "install", "-q", package], check=True)
    importlib.invalidate_caches()'''


def pin_colab(nb, url: str, ref: str | None) -> bool:
    """Pin the Colab cell of the notebook ``nb`` (a ``NotebookNode``) to ``ref``; returns
    whether the notebook has a Colab cell."""
    for cell in nb.cells:
        if _is_colab_cell(cell):
            cell.source = colab_source(url, ref)
            return True
    return False


def colab_cell(url: str):
    """The Colab cell as a locked, ungraded nbgrader cell (grade_id ``colab_install``)."""
    cell = nbformat.v4.new_code_cell(colab_source(url), id=COLAB_GRADE_ID.replace("_", "-"))
    cell.metadata["nbgrader"] = {"grade": False, "grade_id": COLAB_GRADE_ID, "locked": True,
                                 "schema_version": 3, "solution": False}
    cell.metadata["tags"] = ["colab"]
    return cell


def ensure_colab_cell(path: Path, url: str) -> bool:
    """Make the notebook's first cell the Colab cell (added, or its source brought up to date);
    every other cell and its metadata is kept. Returns whether the file changed."""
    nb = nbformat.read(path, as_version=4)
    first = nb.cells[0] if nb.cells else None
    if first is not None and first.metadata.get("nbgrader", {}).get("grade_id") == COLAB_GRADE_ID:
        if first.source == colab_source(url):
            return False
        first.source = colab_source(url)
    else:
        nb.cells.insert(0, colab_cell(url))
    nbformat.write(nb, path)
    return True


def colab_problems(path: Path, url: str, ref: str | None = None) -> list[str]:
    """Why the notebook's first cell is not the Colab cell (pinned to ``ref``; empty list:
    it is)."""
    nb = nbformat.read(path, as_version=4)
    if not nb.cells:
        return [f"{path.name}: no cells"]
    first = nb.cells[0]
    meta = first.metadata.get("nbgrader", {})
    problems = []
    if first.cell_type != "code" or first.source != colab_source(url, ref):
        problems.append(f"{path.name}: the first cell is not the Colab cell for {url}"
                        + (f" at {ref}" if ref else ""))
    if meta.get("grade_id") != COLAB_GRADE_ID or not meta.get("locked") or meta.get("grade"):
        problems.append(f"{path.name}: the Colab cell must be locked, ungraded, "
                        f"grade_id {COLAB_GRADE_ID!r}")
    return problems


# -------------------------------------------------------------------------------------------
# explore notebooks: a chapter page's widget cells, with what they need, for Jupyter and Colab
# -------------------------------------------------------------------------------------------
#: where the explore notebooks go, in the bundle and on the website (``NN-slug.ipynb``)
EXPLORE_DIR = "book/explore"


def _is_widget_cell(cell) -> bool:
    """A page's interactive cell: not executed by the build (``skip-execution``), uses widgets."""
    tags = cell.get("metadata", {}).get("tags", [])
    return (cell.cell_type == "code" and "skip-execution" in tags
            and ("ipywidgets" in cell.source or "widgets." in cell.source))


def _names(source: str) -> tuple[set[str], set[str]]:
    """(names a cell defines at top level, names it reads), from its code (magics dropped)."""
    import ast
    import builtins

    code = "\n".join("" if ln.lstrip().startswith(("%", "!")) else ln
                     for ln in source.splitlines())
    tree = ast.parse(code)
    defined: set[str] = set()
    for node in tree.body:
        for sub in ast.walk(node) if not isinstance(
                node, (ast.FunctionDef, ast.AsyncFunctionDef, ast.ClassDef)) else [node]:
            if isinstance(sub, (ast.FunctionDef, ast.AsyncFunctionDef, ast.ClassDef)):
                defined.add(sub.name)
            elif isinstance(sub, (ast.Import, ast.ImportFrom)):
                defined |= {(a.asname or a.name).split(".")[0] for a in sub.names}
            elif isinstance(sub, ast.Name) and isinstance(sub.ctx, ast.Store):
                defined.add(sub.id)
    # names bound anywhere in the cell (function arguments and locals, loop and comprehension
    # variables) are not read from earlier cells: an over-approximation that is fine here
    bound = {n.id for n in ast.walk(tree) if isinstance(n, ast.Name)
             and isinstance(n.ctx, (ast.Store, ast.Del))}
    bound |= {a.arg for n in ast.walk(tree) if isinstance(n, ast.arguments)
              for a in [*n.posonlyargs, *n.args, *n.kwonlyargs, n.vararg, n.kwarg] if a}
    used = {n.id for n in ast.walk(tree) if isinstance(n, ast.Name) and isinstance(n.ctx, ast.Load)}
    return defined, used - bound - defined - set(dir(builtins)) - {"display", "get_ipython"}


def explore_notebook(root: Path, chapter, url: str | None = None, ref: str | None = None):
    """The chapter's explore notebook (``nbformat`` v4), or ``None`` if its page has no widget
    cell: the Colab cell, a title with a link to the page, the page's code cells that the
    widget cells need (found by the names they define and read, in page order), and each
    widget cell under the heading of its section. Generated from the page, never edited."""
    from myst_nb.core.read import read_myst_markdown_notebook

    page = root / chapter.page
    if not page.exists():
        return None
    cells = read_myst_markdown_notebook(page.read_text()).cells
    widgets = [i for i, c in enumerate(cells) if _is_widget_cell(c)]
    if not widgets:
        return None
    keep: set[int] = set(widgets)
    for w in widgets:
        defined, needed = _names(cells[w].source)
        needed -= defined
        for i in range(w - 1, -1, -1):
            c = cells[i]
            if c.cell_type != "code" or _is_widget_cell(c):
                continue
            d, u = _names(c.source)
            if d & needed:
                keep.add(i)
                needed = (needed - d) | (u - d)
        if needed:
            raise RuntimeError(f"{chapter.page}: the widget cell {w} reads {sorted(needed)}, "
                               "which no earlier code cell of the page defines")
    site = website_url(root) if (root / "_config.yml").exists() else ""
    link = f"{site}book/{chapter.slug}.html" if site else f"book/{chapter.slug}.md"
    nb = nbformat.v4.new_notebook()
    nb.metadata["kernelspec"] = {"display_name": "Python 3", "language": "python",
                                 "name": "python3"}
    if url is not None:
        nb.cells.append(colab_cell(url))
        pin_colab(nb, url, ref)
    nb.cells.append(nbformat.v4.new_markdown_cell(
        f"# Chapter {chapter.number} — {chapter.title}: explore\n\n"
        f"The interactive figures of [the chapter's page]({link}), which the website cannot "
        "run. Run every cell from the top (*Run → Run All Cells*); then move the sliders. "
        "On Colab the first cell installs the course's `rl101` package."))
    heading = re.compile(r"^#{2,3}\s+(.+)$", re.M)
    for i in sorted(keep):
        if i in widgets:
            title = None
            for j in range(i - 1, -1, -1):
                if cells[j].cell_type == "markdown":
                    found = heading.findall(cells[j].source)
                    if found:
                        title = found[-1].strip()
                        break
            if title:
                nb.cells.append(nbformat.v4.new_markdown_cell(f"## {title}"))
        code = nbformat.v4.new_code_cell(cells[i].source)
        nb.cells.append(code)
    for k, cell in enumerate(nb.cells):  # stable ids: the same page gives the same bytes
        cell["id"] = cell.get("id") if cell.get("id") == COLAB_GRADE_ID.replace("_", "-") \
            else f"explore-{k}"
    return nb


def explore_notebooks(root: Path, url: str | None = None,
                      ref: str | None = None) -> dict[str, object]:
    """slug -> explore notebook, for every chapter whose page has widget cells."""
    out = {}
    for c in CHAPTERS:
        nb = explore_notebook(root, c, url, ref)
        if nb is not None:
            out[c.slug] = nb
    return out


def website_url(root: Path) -> str:
    """The website's address (``html.baseurl`` of ``_config.yml``), ending in ``/``."""
    import yaml

    url = ((yaml.safe_load((root / "_config.yml").read_text()) or {}).get("html") or {}).get(
        "baseurl", "")
    return str(url).rstrip("/") + "/" if url else ""


def release_tag(root: Path, releases: list[Path] | None = None) -> str:
    """The tag of the student bundle's release: ``v<rl101 version>-<hash>`` of what the bundle
    is made of (release notebooks, the shipped package, the chapter pages the explore
    notebooks come from). The bundle's git repository carries it as a tag, and every Colab
    cell it ships (and the website's downloads) installs the package at exactly that tag."""
    import rl101

    h = hashlib.sha256()
    if releases is None:
        releases = [root / "course" / "release" / n / f"{n}.ipynb" for n in assignments(root)]
    for nb in sorted(releases, key=lambda p: p.name):
        if nb.exists():
            h.update(nb.name.encode() + b"\0" + nb.read_bytes() + b"\0")
    package = package_dir()
    for f in shipped_files(package):
        h.update(str(f.relative_to(package)).encode() + b"\0" + f.read_bytes() + b"\0")
    for c in CHAPTERS:
        page = root / c.page
        if page.exists():
            h.update(c.page.encode() + b"\0" + page.read_bytes() + b"\0")
    return f"v{rl101.__version__}-{h.hexdigest()[:10]}"


def student_notebook(release: Path, url: str, ref: str) -> bytes:
    """A release notebook as students get it (bundle, website download): Colab cell pinned."""
    nb = nbformat.read(release, as_version=4)
    pin_colab(nb, url, ref)
    return (nbformat.writes(nb) + "\n").encode("utf-8")


# -------------------------------------------------------------------------------------------
# the student bundle
# -------------------------------------------------------------------------------------------
#: rl101 subpackages that stay on the instructor's side
PRIVATE_PACKAGES = ("instructor", "bench")
#: runtime dependencies of the instructor's install that students never need
INSTRUCTOR_DEPENDENCIES = ("nbgrader", "jupyter-book", "django-static-mathjax")
#: the chapters' torch: any 2.x from 2.2 on (students install the CPU build, see the README)
TORCH_REQUIREMENT = "torch>=2.2"


def package_dir() -> Path:
    """The ``rl101`` package the notebooks are generated with (and the bundle ships)."""
    return Path(__file__).resolve().parents[1]


def shipped_files(package: Path | None = None) -> list[Path]:
    """The package's Python files that students get: everything but :data:`PRIVATE_PACKAGES`."""
    package = package or package_dir()
    return sorted(p for p in package.rglob("*.py")
                  if "__pycache__" not in p.parts
                  and p.relative_to(package).parts[0] not in PRIVATE_PACKAGES)


def shipped_modules(package: Path | None = None) -> list[str]:
    """Dotted names of the shipped modules (``rl101``, ``rl101.dp``, ``rl101.envs.maze``...)."""
    package = package or package_dir()
    out = []
    for p in shipped_files(package):
        parts = ("rl101", *p.relative_to(package).with_suffix("").parts)
        out.append(".".join(parts[:-1] if parts[-1] == "__init__" else parts))
    return out


def third_party_imports(files: list[Path]) -> set[str]:
    """Top-level names of the non-standard-library modules that ``files`` import."""
    import ast

    names: set[str] = set()
    for path in files:
        for node in ast.walk(ast.parse(path.read_text(), str(path))):
            if isinstance(node, ast.Import):
                names |= {a.name.split(".")[0] for a in node.names}
            elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
                names.add(node.module.split(".")[0])
    return {n for n in names
            if n not in sys.stdlib_module_names and n not in {"rl101", "__future__"}}


def _canonical(name: str) -> str:
    return re.sub(r"[-_.]+", "-", name).lower()


def _requirement_name(spec: str) -> str:
    return _canonical(re.match(r"\s*([A-Za-z0-9][A-Za-z0-9._-]*)", spec).group(1))


def student_dependencies(root: Path | None = None, package: Path | None = None) -> list[str]:
    """The bundle's dependencies: the distributions that the shipped modules import, with the
    version ranges of the instructor's ``pyproject.toml``, plus torch (the deep chapters);
    torch as :data:`TORCH_REQUIREMENT`, never an exact pin. Derived, so it cannot drift."""
    import importlib.metadata
    import tomllib

    package = package or package_dir()
    pyproject = (root / "pyproject.toml") if root else None
    if pyproject is None or not pyproject.exists():
        pyproject = package.parent / "pyproject.toml"
    specs = {_requirement_name(d): d.strip()
             for d in tomllib.loads(pyproject.read_text())["project"]["dependencies"]}
    providers = importlib.metadata.packages_distributions()
    deps = {"torch": TORCH_REQUIREMENT}
    for mod in sorted(third_party_imports(shipped_files(package))):
        if mod not in providers:
            raise RuntimeError(f"shipped rl101 code imports {mod!r}, which no installed "
                               "distribution provides")
        dist = _canonical(sorted(providers[mod])[0])
        if dist in INSTRUCTOR_DEPENDENCIES:
            raise RuntimeError(f"shipped rl101 code imports {mod!r}, an instructor dependency "
                               f"({dist}); move that code to rl101/instructor/")
        deps.setdefault(dist, specs.get(dist, dist))
    return [deps[k] for k in sorted(deps)]


def student_pyproject(root: Path | None = None) -> str:
    """The bundle's ``pyproject.toml``: the shipped package and :func:`student_dependencies`;
    no console script, no instructor dependency."""
    import rl101

    deps = "".join(f"    {json.dumps(d)},\n" for d in student_dependencies(root))
    return f'''[build-system]
requires = ["setuptools>=68", "wheel"]
build-backend = "setuptools.build_meta"

[project]
name = "rl101"
version = "{rl101.__version__}"
description = "The rl101 course book's package: reference implementations, environments, grading"
readme = "README.md"
requires-python = ">=3.11"
license = {{ text = "MIT" }}
dependencies = [
{deps}]

[tool.setuptools.packages.find]
include = ["rl101*"]
'''


#: the bundle's install files: laptop, Binder (the CPU build of torch, then the package)
LAPTOP_REQUIREMENTS = """# the rl101 package (this folder), JupyterLab; torch first: see README.md
.
jupyterlab>=4
"""
BINDER_REQUIREMENTS = f"""# the CPU build of torch (PyPI's Linux torch is a multi-GB CUDA build):
# the +cpu local version of this index ranks above PyPI's for the same release
--extra-index-url https://download.pytorch.org/whl/cpu
{TORCH_REQUIREMENT}
"""
BINDER_POSTBUILD = """#!/bin/bash
# the rl101 package of this repository (repo2docker runs this from the repository's root,
# after binder/requirements.txt has installed torch's CPU build)
set -euo pipefail
pip install --no-cache-dir .
"""

BUNDLE_README = """# rl101: student notebooks

The exercise notebooks of the rl101 course book, as handed out to students
(`book/exercises/NN-slug.ipynb`), the explore notebooks with the chapters' sliders
({explore}), and the `rl101` package they import. Read the chapters on the course
website: <{site}>.

This is release `{tag}` (the file `RELEASE`, and the git tag of this commit). MIT licence
(`LICENSE`).

## Three ways in

- **Colab**: the launch button of a page opens its notebook on Colab; its first cell
  installs this repository's `rl101` package there, at this release
  (`pip install "rl101 @ git+{url}@{tag}"`: an older notebook never gets a newer
  package), and does nothing anywhere else.
- **Binder**: the launch button builds `binder/` (torch's CPU build, then this package).
- **Your laptop** (Python 3.11 or later):

      python -m venv .venv && . .venv/bin/activate
      pip install torch --index-url https://download.pytorch.org/whl/cpu   # the CPU build
      pip install -r requirements.txt                                      # rl101 and JupyterLab
      jupyter lab book/

  (On Linux a plain `pip install torch` pulls a CUDA build of several GB; on macOS and
  Windows it is the CPU build anyway. Any torch >= 2.2 works.)

Fill in the cells marked `# YOUR CODE HERE`, run the visible tests, and hand in the notebook.
"""


def write_bundle(dest: Path, root: Path | None = None) -> Path:
    """Write the public student bundle to ``dest`` (created; must be empty or absent)."""
    root = root or repo_root()
    dest = Path(dest).resolve()
    if dest.exists() and any(dest.iterdir()):
        raise SystemExit(f"rl101 bundle: {dest} is not empty; give a new or empty directory")
    if root.resolve() in [dest, *dest.parents]:
        raise SystemExit("rl101 bundle: the bundle must go outside the instructor's checkout")
    url = student_repository(root)
    releases = generate_release(root)
    problems = [p for nb in releases for p in colab_problems(nb, url)]
    if problems:
        raise SystemExit("rl101 bundle: " + "; ".join(problems)
                         + " (rl101 colab-cell puts it into course/source)")
    tag = release_tag(root, releases)
    (dest / "book" / "exercises").mkdir(parents=True)
    for nb in releases:  # the Colab cell pinned to this release's tag
        (dest / "book" / "exercises" / nb.name).write_bytes(student_notebook(nb, url, tag))
    explore = explore_notebooks(root, url, tag)
    if explore:
        (dest / EXPLORE_DIR).mkdir(parents=True)
        for slug, nb in explore.items():
            (dest / EXPLORE_DIR / f"{slug}.ipynb").write_text(nbformat.writes(nb) + "\n")
    package = package_dir()  # the rl101 the notebooks were generated with
    for src in shipped_files(package):
        target = dest / "rl101" / src.relative_to(package)
        target.parent.mkdir(parents=True, exist_ok=True)
        shutil.copy2(src, target)
    (dest / "pyproject.toml").write_text(student_pyproject(root))
    site = website_url(root)
    (dest / "README.md").write_text(BUNDLE_README.format(
        url=url, tag=tag, site=site or "(the course website)",
        explore=", ".join(f"`{EXPLORE_DIR}/{s}.ipynb`" for s in explore) or "none"))
    (dest / "LICENSE").write_text(bundle_license(root))
    (dest / "RELEASE").write_text(tag + "\n")
    (dest / "requirements.txt").write_text(LAPTOP_REQUIREMENTS)
    (dest / "binder").mkdir()
    (dest / "binder" / "requirements.txt").write_text(BINDER_REQUIREMENTS)
    (dest / "binder" / "postBuild").write_text(BINDER_POSTBUILD)
    (dest / "binder" / "postBuild").chmod(0o755)
    (dest / ".gitignore").write_text("__pycache__/\n.ipynb_checkpoints/\n.venv/\n")
    leaks = [str(p) for p in dest.rglob("*") if p.is_file() and p.suffix in {".ipynb", ".py"}
             and any(m in p.read_text(errors="ignore") for m in MARKERS)]
    if leaks:
        raise RuntimeError(f"bundle contains solution or hidden-test markers: {leaks}")
    tagged = _git_release(dest, tag)
    print(f"rl101 bundle: wrote {len(releases)} exercise notebooks, {len(explore)} explore "
          f"notebooks and the rl101 package to {dest}, release {tag}"
          + (" (a git repository: commit and tag made; push both: git push --tags)"
             if tagged else " (git not found: commit it and tag the commit " + tag + ")"))
    return dest


def _git_release(dest: Path, tag: str) -> bool:
    """Make ``dest`` a git repository with one commit tagged ``tag`` (what the Colab cells
    install). Returns False when git is not installed."""
    git = shutil.which("git")
    if git is None:
        return False
    env = {**os.environ, "GIT_AUTHOR_NAME": "rl101 bundle", "GIT_COMMITTER_NAME": "rl101 bundle",
           "GIT_AUTHOR_EMAIL": "rl101@localhost", "GIT_COMMITTER_EMAIL": "rl101@localhost"}
    for args in (["init", "-q", "-b", "main"], ["add", "-A"],
                 ["commit", "-q", "-m", f"rl101 student bundle {tag}"],
                 ["tag", "-a", tag, "-m", f"rl101 student bundle {tag}"]):
        subprocess.run([git, *args], cwd=dest, check=True, env=env, capture_output=True)
    return True


def bundle_license(root: Path) -> str:
    """The bundle's LICENSE: MIT (the student package's licence, see its pyproject.toml)."""
    import yaml

    cfg = yaml.safe_load((root / "_config.yml").read_text()) or {}
    holder = f"{cfg.get('copyright', '')} {cfg.get('author', 'the rl101 course team')}".strip()
    return f"""MIT License

Copyright (c) {holder}

Permission is hereby granted, free of charge, to any person obtaining a copy
of this software and associated documentation files (the "Software"), to deal
in the Software without restriction, including without limitation the rights
to use, copy, modify, merge, publish, distribute, sublicense, and/or sell
copies of the Software, and to permit persons to whom the Software is
furnished to do so, subject to the following conditions:

The above copyright notice and this permission notice shall be included in all
copies or substantial portions of the Software.

THE SOFTWARE IS PROVIDED "AS IS", WITHOUT WARRANTY OF ANY KIND, EXPRESS OR
IMPLIED, INCLUDING BUT NOT LIMITED TO THE WARRANTIES OF MERCHANTABILITY,
FITNESS FOR A PARTICULAR PURPOSE AND NONINFRINGEMENT. IN NO EVENT SHALL THE
AUTHORS OR COPYRIGHT HOLDERS BE LIABLE FOR ANY CLAIM, DAMAGES OR OTHER
LIABILITY, WHETHER IN AN ACTION OF CONTRACT, TORT OR OTHERWISE, ARISING FROM,
OUT OF OR IN CONNECTION WITH THE SOFTWARE OR THE USE OR OTHER DEALINGS IN THE
SOFTWARE.
"""
