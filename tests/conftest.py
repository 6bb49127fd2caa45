"""Shared fixtures: throwaway copies of the course and the book, so that tests never touch the
checkout's generated folders (release/, submitted/, gradebook.db, _build/)."""

from __future__ import annotations

import os
import shutil
from pathlib import Path

import nbformat
import pytest

ROOT = Path(__file__).resolve().parent.parent
ARTIFACTS = ROOT / "test-artifacts"

os.environ.setdefault("MPLBACKEND", "Agg")


def make_workspace(dest: Path, *, book: bool = True) -> Path:
    """Copy what the pipeline needs (config, book pages, course sources) into ``dest``."""
    dest.mkdir(parents=True, exist_ok=True)
    for name in ("_config.yml", "_toc.yml"):
        shutil.copy2(ROOT / name, dest / name)
    (dest / "course").mkdir(exist_ok=True)
    shutil.copy2(ROOT / "course" / "nbgrader_config.py", dest / "course" / "nbgrader_config.py")
    shutil.copytree(ROOT / "course" / "source", dest / "course" / "source", dirs_exist_ok=True)
    if book:
        shutil.copytree(ROOT / "book", dest / "book", dirs_exist_ok=True,
                        ignore=shutil.ignore_patterns("exercises", ".ipynb_checkpoints"))
    return dest


def assignments() -> list[str]:
    """The chapters' assignment names, from the chapter registry (in chapter order)."""
    from rl101.instructor.chapters import slugs

    return slugs()


def strip_markers(source: str) -> str:
    """The full solution: the source cell without nbgrader's solution markers."""
    return "\n".join(ln for ln in source.splitlines()
                     if "### BEGIN SOLUTION" not in ln and "### END SOLUTION" not in ln)


def solved_notebook(root: Path, assignment: str, replace: dict[str, str] | None = None):
    """The release notebook with every solution cell filled in from the instructor's source,
    except the cells named in ``replace`` (grade_id -> source), which get that source."""
    replace = replace or {}
    src = nbformat.read(root / "course" / "source" / assignment / f"{assignment}.ipynb", 4)
    rel = nbformat.read(root / "course" / "release" / assignment / f"{assignment}.ipynb", 4)
    solutions = {c.metadata["nbgrader"]["grade_id"]: strip_markers(c.source)
                 for c in src.cells if c.metadata.get("nbgrader", {}).get("solution")}
    for cell in rel.cells:
        meta = cell.metadata.get("nbgrader", {})
        if meta.get("solution"):
            gid = meta["grade_id"]
            cell.source = replace.get(gid, solutions[gid])
    unknown = set(replace) - set(solutions)
    if unknown:
        raise KeyError(f"no solution cells {unknown} in {assignment}")
    return rel


def submit(root: Path, assignment: str, student: str, nb=None, *, raw: str | None = None):
    folder = root / "course" / "submitted" / student / assignment
    folder.mkdir(parents=True, exist_ok=True)
    path = folder / f"{assignment}.ipynb"
    if raw is not None:
        path.write_text(raw)
    else:
        nbformat.write(nb, path)
    return path


def cell_scores(root: Path, assignment: str) -> dict[str, dict[str, tuple[float, float]]]:
    """student -> grade_id -> (score, max_score), read from the gradebook."""
    from nbgrader.api import Gradebook

    out: dict[str, dict[str, tuple[float, float]]] = {}
    with Gradebook(f"sqlite:///{root / 'course' / 'gradebook.db'}") as gb:
        for sub in gb.assignment_submissions(assignment):
            out[sub.student_id] = {g.name: (float(g.score), float(g.max_score))
                                   for nb in sub.notebooks for g in nb.grades}
    return out


@pytest.fixture(scope="session")
def artifacts() -> Path:
    ARTIFACTS.mkdir(exist_ok=True)
    return ARTIFACTS


@pytest.fixture(scope="session")
def postgres():
    """A throw-away PostgreSQL server on 127.0.0.1 (tests/pgserver.py); ``.create_database(name)``
    gives a fresh database's SQLAlchemy URL. Skips without the binaries, except under CI
    (``CI=true``), where .ci/run installs them and a missing server is a failure."""
    from pgserver import pg_bindir, postgres_server

    if pg_bindir() is None:
        msg = "PostgreSQL is not installed (apt-get install postgresql; .ci/run does)"
        if os.environ.get("CI", "").lower() == "true":
            pytest.fail(msg)
        pytest.skip(msg)
    with postgres_server() as server:
        yield server


@pytest.fixture(scope="session")
def pg_url(postgres) -> str:
    """SQLAlchemy URL (``postgresql+psycopg://...``) of a fresh database on that server."""
    return postgres.create_database("rl101")
