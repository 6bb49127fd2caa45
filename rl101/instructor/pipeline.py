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
    # slow optional import less per nbgrader process)
    cmd = [sys.executable, "-c", "import runpy, rl101.instructor; "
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
    """Does the course's SQLite gradebook hold the assignment? (False when unsure.)"""
    import sqlite3

    if os.environ.get("RL101_DB_URL"):
        return False  # another database: let nbgrader update it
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
    out = []
    for name in names or assignments(root):
        nb = root / "course" / "release" / name / f"{name}.ipynb"
        key = _release_key(root, name)
        if force or not _release_is_current(root, name, key):
            _stamp_path(root, name).unlink(missing_ok=True)
            nbgrader(root, "generate_assignment", name, "--force", "--log-level=WARN")
            if not nb.exists():
                raise RuntimeError(f"nbgrader did not produce {nb}")
            _stamp_path(root, name).write_text(json.dumps(
                {"key": key, "release": hashlib.sha256(nb.read_bytes()).hexdigest()}))
        out.append(nb)
    return out


#: a heading that numbers itself ("## 1. The Bellman equation", "### 7a) ..."): on the website
#: Sphinx numbers the exercise page's sections too, which would read "2.14.1. 1. The ..."
_NUMBERED_HEADING = re.compile(r"^(#{1,6})[ \t]+(\d+[a-z]?)[.)][ \t]+(?=\S)", re.M)


def website_headings(source: str) -> str:
    """A markdown cell's text with self-numbered headings renamed for the website:
    ``## 2. Title`` becomes ``## Exercise 2 — Title``, as the other chapters write them, so that
    the page reads "2.14.2. Exercise 2 — Title" and not "2.14.2. 2. Title"."""
    return _NUMBERED_HEADING.sub(lambda m: f"{m.group(1)} Exercise {m.group(2)} — ", source)


def _website_notebook(nb: Path) -> bytes:
    """The bytes of a release notebook as the website shows it (:func:`website_headings`)."""
    raw = nb.read_bytes()
    book = nbformat.reads(raw.decode("utf-8"), as_version=4)
    changed = False
    for cell in book.cells:
        if cell.cell_type == "markdown":
            text = website_headings(cell.source)
            changed |= text != cell.source
            cell.source = text
    return (nbformat.writes(book) + "\n").encode("utf-8") if changed else raw


def place_exercises(root: Path, releases: list[Path]) -> list[Path]:
    """Copy release notebooks to ``book/exercises/`` (generated, git-ignored), with
    self-numbered headings renamed (:func:`website_headings`; the bundle keeps the release).

    An unchanged notebook is left as it is (same bytes), so Sphinx sees nothing to rebuild;
    anything else in the folder is removed.
    """
    dest = root / "book" / "exercises"
    dest.mkdir(parents=True, exist_ok=True)
    placed = []
    for nb in releases:
        target = dest / nb.name
        data = _website_notebook(nb)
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


def colab_source(url: str) -> str:
    """The source of the Colab cell: installs the student package on Colab, nothing elsewhere."""
    return f'''# On Google Colab: install the course's rl101 package (elsewhere: nothing to do).
import os
import sys

if "google.colab" in sys.modules or "COLAB_RELEASE_TAG" in os.environ:
    import importlib
    import subprocess

    package = "rl101 @ git+{url}"
    subprocess.run([sys.executable, "-m", "pip", "install", "-q", package], check=True)
    importlib.invalidate_caches()'''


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


def colab_problems(path: Path, url: str) -> list[str]:
    """Why the notebook's first cell is not the Colab cell (empty list: it is)."""
    nb = nbformat.read(path, as_version=4)
    if not nb.cells:
        return [f"{path.name}: no cells"]
    first = nb.cells[0]
    meta = first.metadata.get("nbgrader", {})
    problems = []
    if first.cell_type != "code" or first.source != colab_source(url):
        problems.append(f"{path.name}: the first cell is not the Colab cell for {url}")
    if meta.get("grade_id") != COLAB_GRADE_ID or not meta.get("locked") or meta.get("grade"):
        problems.append(f"{path.name}: the Colab cell must be locked, ungraded, "
                        f"grade_id {COLAB_GRADE_ID!r}")
    return problems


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
(`book/exercises/NN-slug.ipynb`), with the `rl101` package they import.

## Three ways in

- **Colab**: the launch button of an exercise page opens its notebook on Colab; its first
  cell installs this repository's `rl101` package there (`pip install "rl101 @ git+{url}"`)
  and does nothing anywhere else.
- **Binder**: the launch button builds `binder/` (torch's CPU build, then this package).
- **Your laptop** (Python 3.11 or later):

      python -m venv .venv && . .venv/bin/activate
      pip install torch --index-url https://download.pytorch.org/whl/cpu   # the CPU build
      pip install -r requirements.txt                                      # rl101 and JupyterLab
      jupyter lab book/exercises/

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
    (dest / "book" / "exercises").mkdir(parents=True)
    for nb in releases:
        shutil.copy2(nb, dest / "book" / "exercises" / nb.name)
    package = package_dir()  # the rl101 the notebooks were generated with
    for src in shipped_files(package):
        target = dest / "rl101" / src.relative_to(package)
        target.parent.mkdir(parents=True, exist_ok=True)
        shutil.copy2(src, target)
    (dest / "pyproject.toml").write_text(student_pyproject(root))
    (dest / "README.md").write_text(BUNDLE_README.format(url=url))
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
    print(f"rl101 bundle: wrote {len(releases)} notebooks and the rl101 package to {dest}")
    return dest
