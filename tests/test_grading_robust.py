"""One broken submission never stops or corrupts the grading of the others (pipeline issue).

A batch mixing good submissions with an invalid JSON file, a file that is JSON but not a
notebook, deleted and renamed cells, a kernel that dies, an infinite loop and a memory bomb is
graded by ``rl101 grade``; the good ones get full marks, each broken one is reported and graded
as far as it can be, and grading the batch again gives the same grades.
"""

from __future__ import annotations

import csv
import os

import nbformat
import pytest
from conftest import assignments, make_workspace, solved_notebook, submit

ASSIGNMENT = assignments()[0]
pytestmark = pytest.mark.xdist_group("robust")


def _first(nb, *, solution: bool):
    for cell in nb.cells:
        meta = cell.metadata.get("nbgrader", {})
        if meta.get("solution") == solution and (solution or meta.get("grade")):
            return cell
    raise LookupError("no such cell")


def _with_code(root, extra: str):
    nb = solved_notebook(root, ASSIGNMENT)
    cell = _first(nb, solution=True)
    cell.source = extra + "\n" + cell.source  # before the solution: its exercise is lost
    return nb


@pytest.fixture(scope="module")
def batch(tmp_path_factory):
    from rl101.instructor.grader import grade
    from rl101.instructor.pipeline import generate_release

    root = make_workspace(tmp_path_factory.mktemp("robust"), book=False)
    generate_release(root, [ASSIGNMENT])
    full = solved_notebook(root, ASSIGNMENT)
    submit(root, ASSIGNMENT, "good1", full)
    submit(root, ASSIGNMENT, "good2", full)
    submit(root, ASSIGNMENT, "invalid-json", raw='{"cells": [ {"cell_type": "code", ')
    submit(root, ASSIGNMENT, "not-a-notebook", raw='{"cells": 5, "nbformat": 4}')

    deleted = solved_notebook(root, ASSIGNMENT)
    deleted.cells.remove(_first(deleted, solution=False))
    submit(root, ASSIGNMENT, "deleted-test-cell", deleted)

    renamed = solved_notebook(root, ASSIGNMENT)
    _first(renamed, solution=True).metadata["nbgrader"]["grade_id"] = "my_own_name"
    test_cell = _first(renamed, solution=False)
    test_cell.metadata["nbgrader"]["grade_id"] = "renamed_test"
    submit(root, ASSIGNMENT, "renamed-cells", renamed)

    submit(root, ASSIGNMENT, "kernel-dies", _with_code(root, "import os\nos._exit(1)"))
    submit(root, ASSIGNMENT, "infinite-loop", _with_code(root, "while True:\n    pass"))
    submit(root, ASSIGNMENT, "memory-bomb", _with_code(
        root, "_hog = []\nwhile True:\n    _hog.append(bytearray(2**28))"))

    old = os.environ.get("RL101_CELL_TIMEOUT")
    os.environ["RL101_CELL_TIMEOUT"] = "10"
    try:
        first = {r.student: r for r in grade(ASSIGNMENT, root=root, jobs=2, progress=False)}
        csv1 = (root / "course" / f"grades-{ASSIGNMENT}.csv").read_text()
        second = {r.student: r for r in grade(ASSIGNMENT, root=root, jobs=2, progress=False,
                                              feedback=False)}
        csv2 = (root / "course" / f"grades-{ASSIGNMENT}.csv").read_text()
    finally:
        if old is None:
            os.environ.pop("RL101_CELL_TIMEOUT", None)
        else:
            os.environ["RL101_CELL_TIMEOUT"] = old
    return {"root": root, "first": first, "second": second, "csv1": csv1, "csv2": csv2}


def test_good_submissions_get_full_marks(batch):
    for s in ("good1", "good2"):
        r = batch["first"][s]
        assert r.score == r.max_score > 0, (s, r)
        assert not r.problems


def test_malformed_notebooks_are_reported_and_scored_zero(batch):
    for s, why in (("invalid-json", "not valid JSON"), ("not-a-notebook", "not a valid Jupyter")):
        r = batch["first"][s]
        assert r.score == 0 and r.max_score == batch["first"]["good1"].max_score
        assert any(why in p for p in r.problems), r.problems
    # the broken file is left as it was handed in (no data lost)
    raw = (batch["root"] / "course" / "submitted" / "invalid-json" / ASSIGNMENT
           / f"{ASSIGNMENT}.ipynb").read_text()
    assert raw.startswith('{"cells": [')


def test_deleted_cells_are_restored_and_graded(batch):
    r = batch["first"]["deleted-test-cell"]
    assert r.score == r.max_score, r
    assert any("restored" in f for f in r.flags)


def test_renamed_cells_do_not_stop_grading(batch):
    """A solution cell whose grade_id was changed is recognised by its place (only the
    release's solution cells run) and said so; the renamed test cell is restored."""
    r = batch["first"]["renamed-cells"]
    assert not r.problems, r.problems
    assert r.score == r.max_score, r
    assert any("'my_own_name' changed; graded as the release's solution cell" in f
               for f in r.flags), r.flags


def test_a_dying_kernel_costs_only_its_cell(batch):
    r = batch["first"]["kernel-dies"]
    assert not r.problems, r.problems
    assert r.dead_kernels >= 1
    assert 0 < r.score < r.max_score


def test_an_infinite_loop_times_out_and_the_rest_is_graded(batch):
    r = batch["first"]["infinite-loop"]
    assert not r.problems, r.problems
    assert r.timeouts >= 1
    assert 0 < r.score < r.max_score


def test_a_memory_bomb_is_contained(batch):
    r = batch["first"]["memory-bomb"]
    assert not r.problems, r.problems
    assert 0 < r.score < r.max_score
    assert r.errors + r.dead_kernels >= 1


def test_regrading_is_idempotent(batch):
    def rows(text):
        return sorted(tuple(row) for row in csv.reader(text.splitlines()))

    assert rows(batch["csv1"]) == rows(batch["csv2"])
    for s, r in batch["first"].items():
        assert batch["second"][s].score == r.score
    nb = nbformat.read(batch["root"] / "course" / "submitted" / "good1" / ASSIGNMENT
                       / f"{ASSIGNMENT}.ipynb", 4)
    assert nb.cells, "the submission itself is never modified"


def test_a_submission_past_its_wall_clock_limit_is_the_one_reported(tmp_path):
    """In one grading process (a shard), a good submission, then one that sleeps past the
    per-submission limit, then another good one: the sleeper alone is stopped and reported;
    the one before it (whose feedback runs in a thread while the sleeper's kernel starts) is
    neither held back by it nor blamed for it, and the one after it is graded in a new
    process."""
    from rl101.instructor.grader import grade
    from rl101.instructor.pipeline import generate_release

    root = make_workspace(tmp_path / "ws", book=False)
    generate_release(root, [ASSIGNMENT])
    full = solved_notebook(root, ASSIGNMENT)
    submit(root, ASSIGNMENT, "a-good", full)
    submit(root, ASSIGNMENT, "b-sleeps", _with_code(root, "import time\ntime.sleep(600)"))
    submit(root, ASSIGNMENT, "c-good", full)
    old = os.environ.get("RL101_CELL_TIMEOUT")
    os.environ["RL101_CELL_TIMEOUT"] = "300"   # the cell limit is not what stops it
    try:
        run = {r.student: r for r in grade(ASSIGNMENT, root=root, jobs=1, timeout=20,
                                           progress=False)}
    finally:
        if old is None:
            os.environ.pop("RL101_CELL_TIMEOUT", None)
        else:
            os.environ["RL101_CELL_TIMEOUT"] = old
    for s in ("a-good", "c-good"):
        assert not run[s].problems and run[s].score == run[s].max_score > 0, run[s]
        html = root / "course" / "feedback" / s / ASSIGNMENT / f"{ASSIGNMENT}.html"
        assert html.exists(), s
    assert any("TimeoutExpired" in p for p in run["b-sleeps"].problems), run["b-sleeps"]
