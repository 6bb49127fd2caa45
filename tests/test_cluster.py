"""Grading on a real Dask cluster and into a real PostgreSQL gradebook (issue 11).

Real processes throughout: a ``dask scheduler`` and two ``dask worker`` processes over TCP on
127.0.0.1, a throw-away PostgreSQL server (tests/pgserver.py), ``rl101 grade`` as a command. A
handful of chapter-2 submissions: solutions, the release as handed out (blank), a typical wrong answer
from tests/banks, a broken notebook.
"""

from __future__ import annotations

import csv
import json
import os
import subprocess
import sys
import time
from pathlib import Path

import nbformat
import pytest
from conftest import make_workspace, solved_notebook, submit
from pgserver import free_port

pytestmark = [pytest.mark.slow, pytest.mark.xdist_group("cluster")]

ASSIGNMENT = "02-policy-evaluation"
STUDENTS = ["blank", "broken", "sol1", "sol2", "wrong"]


def _wrong_answer():
    from banks import b02_policy_evaluation as bank

    gid, _why, source = bank.WRONG[0]
    return {gid: source}


def _populate(root: Path, students=STUDENTS) -> None:
    release = root / "course" / "release" / ASSIGNMENT / f"{ASSIGNMENT}.ipynb"
    for s in students:
        if s.startswith("sol"):
            submit(root, ASSIGNMENT, s, solved_notebook(root, ASSIGNMENT))
        elif s == "blank":
            submit(root, ASSIGNMENT, s, nbformat.read(release, 4))
        elif s == "wrong":
            submit(root, ASSIGNMENT, s, solved_notebook(root, ASSIGNMENT, _wrong_answer()))
        elif s == "broken":
            submit(root, ASSIGNMENT, s, raw='{"cells": [ {"cell_type": "code", ')


@pytest.fixture(scope="module")
def dask_cluster():
    """A real scheduler and two worker processes (one thread each) over TCP on 127.0.0.1."""
    from rl101.bench.grading import LocalDask

    cluster = LocalDask(2)
    try:
        yield cluster.address
    finally:
        cluster.close()


@pytest.fixture(scope="module")
def course(tmp_path_factory):
    from rl101.instructor.pipeline import generate_release

    root = make_workspace(tmp_path_factory.mktemp("cluster"), book=False)
    generate_release(root, [ASSIGNMENT])
    _populate(root)
    return root


def _rows(path: Path):
    return sorted(tuple(r) for r in csv.reader(path.read_text().splitlines()))


def _table(results):
    from rl101.instructor.grader import summary_table

    # everything but the time column
    return [line.rsplit("|", 2)[0] for line in summary_table(results).splitlines()]


KILLER = r"""
import json, os, signal, sys, time
from distributed import Client

EVENT_TOPIC = sys.argv[2]
with Client(sys.argv[1], timeout=30) as client:
    deadline = time.monotonic() + 600
    while time.monotonic() < deadline:
        events = client.get_events(EVENT_TOPIC)
        if events:
            msg = events[0][1]
            time.sleep(2)  # well inside the shard (it grades several notebooks)
            os.kill(msg["pid"], signal.SIGKILL)
            print(json.dumps(msg), flush=True)
            break
        time.sleep(0.3)
"""


def _start_killer(address: str) -> subprocess.Popen:
    """A separate process (its own Dask client) that waits until a shard starts on some
    worker, then SIGKILLs that worker process."""
    from rl101.instructor.cluster import EVENT_TOPIC

    return subprocess.Popen([sys.executable, "-c", KILLER, address, EVENT_TOPIC],
                            stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True)


@pytest.fixture(scope="module")
def graded(course, dask_cluster):
    """The batch graded on the 2-worker cluster, one worker killed mid-shard; then again on a
    one-worker local cluster."""
    from rl101.instructor.grader import grade

    killer = _start_killer(dask_cluster)
    t0 = time.perf_counter()
    try:
        many = grade(ASSIGNMENT, root=course, scheduler=dask_cluster, shard_size=2,
                     progress=False)
    finally:
        if killer.poll() is None:
            killer.kill()
        out, _ = killer.communicate(30)
    killed = [json.loads(line) for line in out.splitlines() if line.strip()]
    t_many = time.perf_counter() - t0
    csv_many = (course / "course" / f"grades-{ASSIGNMENT}.csv").read_text()
    t0 = time.perf_counter()
    one = grade(ASSIGNMENT, root=course, workers=1, progress=False)
    t_one = time.perf_counter() - t0
    csv_one = (course / "course" / f"grades-{ASSIGNMENT}.csv").read_text()
    return {"many": many, "one": one, "csv_many": csv_many, "csv_one": csv_one,
            "killed": killed, "times": (t_many, t_one)}


def test_grades_on_the_cluster(graded, course):
    by = {r.student: r for r in graded["many"]}
    assert sorted(by) == STUDENTS
    full = by["sol1"].max_score
    assert full > 0
    for s in ("sol1", "sol2"):
        assert by[s].score == full and not by[s].problems, by[s]
    assert by["blank"].score == 0 and not by["blank"].problems
    assert 0 < by["wrong"].score < full
    assert by["broken"].score == 0 and any("not valid JSON" in p for p in by["broken"].problems)
    # the files came back: autograded notebooks and feedback without hidden tests
    for s in ("sol1", "wrong"):
        assert (course / "course" / "autograded" / s / ASSIGNMENT / f"{ASSIGNMENT}.ipynb").exists()
        html = (course / "course" / "feedback" / s / ASSIGNMENT / f"{ASSIGNMENT}.html")
        assert html.exists() and "BEGIN HIDDEN TESTS" not in html.read_text()
        # each student's own feedback (the shard makes it in a thread beside the next student)
        head = f"(Score: {round(float(by[s].score), 2)} / {round(float(full), 2)})"
        assert head in html.read_text(), (s, head)


def test_a_killed_worker_loses_nothing_and_counts_nothing_twice(graded, course):
    from nbgrader.api import Gradebook

    assert graded["killed"], "the test did not manage to kill a worker mid-shard"
    lost = set(graded["killed"][0]["students"])
    notes = " ".join(graded["many"].notes)
    assert "graded again elsewhere" in notes, graded["many"].notes
    by = {r.student: r for r in graded["many"]}
    assert all(not by[s].problems for s in lost - {"broken"}), [by[s] for s in lost]
    with Gradebook(f"sqlite:///{course / 'course' / 'gradebook.db'}") as gb:
        subs = gb.assignment_submissions(ASSIGNMENT)
        assert sorted(s.student_id for s in subs) == [s for s in STUDENTS if s != "broken"]
        n_cells = len(gb.find_assignment(ASSIGNMENT).notebooks[0].grade_cells)
        for sub in subs:
            assert len(sub.notebooks) == 1 and len(sub.notebooks[0].grades) == n_cells


def test_one_worker_and_many_give_the_same_table_and_csv(graded):
    assert _rows_text(graded["csv_one"]) == _rows_text(graded["csv_many"])
    assert _table(graded["one"]) == _table(graded["many"])
    assert not graded["one"].notes


def _rows_text(text: str):
    return sorted(tuple(r) for r in csv.reader(text.splitlines()))


def test_unreachable_scheduler_is_a_clear_error_and_writes_nothing(tmp_path):
    from rl101.instructor.grader import grade

    root = make_workspace(tmp_path, book=False)
    submit(root, ASSIGNMENT, "someone", raw="{}")
    before = sorted(p.relative_to(root) for p in root.rglob("*"))
    t0 = time.perf_counter()
    with pytest.raises(SystemExit, match="did not answer within"):
        grade(ASSIGNMENT, root=root, scheduler=f"tcp://127.0.0.1:{free_port()}",
              connect_timeout=5, progress=False)
    assert time.perf_counter() - t0 < 15
    assert sorted(p.relative_to(root) for p in root.rglob("*")) == before


def test_concurrent_graders_share_a_postgresql_gradebook(tmp_path, postgres):
    """Two `rl101 grade` commands at once (one per machine, one on a local Dask cluster), on
    disjoint students, into one PostgreSQL gradebook: every grade arrives."""
    from nbgrader.api import Gradebook

    from rl101.instructor.pipeline import generate_release

    url = postgres.create_database("concurrent")
    env = {**os.environ, "RL101_DB_URL": url}
    root = make_workspace(tmp_path, book=False)
    os.environ["RL101_DB_URL"] = url
    try:
        generate_release(root, [ASSIGNMENT])
    finally:
        del os.environ["RL101_DB_URL"]
    group_a, group_b = ["sol1", "wrong"], ["blank", "sol2"]
    _populate(root, group_a + group_b)
    cli = [sys.executable, "-m", "rl101.instructor.cli", "grade", ASSIGNMENT, "--no-feedback"]
    a = subprocess.Popen(cli + [x for s in group_a for x in ("--student", s)], env=env,
                         cwd=root, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    b = subprocess.Popen(cli + ["--workers", "1"] + [x for s in group_b for x in ("--student", s)],
                         env=env, cwd=root, stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                         text=True)
    out_a, _ = a.communicate(timeout=600)
    out_b, _ = b.communicate(timeout=600)
    assert a.returncode == 0, out_a[-3000:]
    assert b.returncode == 0, out_b[-3000:]
    assert not (root / "course" / "gradebook.db").exists(), "graded into SQLite, not PostgreSQL"
    with Gradebook(url) as gb:
        scores = {s.student_id: (s.score, s.max_score) for s in gb.assignment_submissions(
            ASSIGNMENT)}
    assert sorted(scores) == sorted(group_a + group_b)
    full = scores["sol1"][1]
    assert scores["sol1"][0] == scores["sol2"][0] == full
    assert scores["blank"][0] == 0 and 0 < scores["wrong"][0] < full


def test_an_interrupted_write_leaves_the_gradebook_as_it_was(graded, course):
    """Ctrl-C in the middle of writing one submission: its transaction is rolled back."""
    from nbgrader.api import Gradebook

    from rl101.instructor.cluster import store_scores

    url = f"sqlite:///{course / 'course' / 'gradebook.db'}"

    def snapshot():
        with Gradebook(url) as gb:
            sub = gb.find_submission(ASSIGNMENT, "wrong")
            return sorted((g.name, g.auto_score) for nb in sub.notebooks for g in nb.grades)

    before = snapshot()

    class Interrupted(dict):
        calls = 0

        def get(self, key, default=None):
            type(self).calls += 1
            if type(self).calls == 3:
                raise KeyboardInterrupt
            return 0.0

    scores = {"timestamp": None, "notebooks": {ASSIGNMENT: {"grades": Interrupted(),
                                                            "comments": {}}}}
    with pytest.raises(KeyboardInterrupt):
        store_scores(url, ASSIGNMENT, "wrong", scores)
    assert snapshot() == before
