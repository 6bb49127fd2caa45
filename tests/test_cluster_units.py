"""Fast checks of the cluster engine's pieces (the real-process tests are in test_cluster.py)."""

from __future__ import annotations

import pytest

from rl101.instructor.cluster import read_tree, replace_tree, shards_of, write_tree


@pytest.mark.parametrize("n,workers,size", [(0, 2, None), (1, 2, None), (7, 2, None),
                                             (60, 2, None), (2000, 100, None), (10, 3, 4)])
def test_every_student_is_in_exactly_one_shard(n, workers, size):
    students = [f"s{i:04d}" for i in range(n)]
    shards = shards_of(students, workers, size)
    assert [s for shard in shards for s in shard] == students
    assert all(1 <= len(shard) <= (size or 8) for shard in shards)
    if n >= 4 * workers and size is None:
        assert len(shards) >= 4 * workers or len(shards[0]) == 8  # enough tasks to balance


def test_trees_round_trip_and_replace_atomically(tmp_path):
    files = {"a.ipynb": b"{}", "data/x.csv": b"1,2\n"}
    write_tree(tmp_path / "one", files)
    assert read_tree(tmp_path / "one") == files
    replace_tree(tmp_path / "one", {"b.ipynb": b"[]"})
    assert read_tree(tmp_path / "one") == {"b.ipynb": b"[]"}
    assert sorted(p.name for p in tmp_path.iterdir()) == ["one"]  # no leftovers


def test_a_returned_path_cannot_escape_its_folder(tmp_path):
    with pytest.raises(ValueError, match="outside"):
        write_tree(tmp_path / "sub", {"../evil.py": b"x"})
    assert not (tmp_path / "evil.py").exists()


# --- the single-machine path: one grading process per shard (rl101.instructor.grader) -------

FAKE_SHARD = r'''
import pickle, sys, time
from pathlib import Path
job, out, mode = Path(sys.argv[1]), Path(sys.argv[2]), sys.argv[3]
students = sorted(pickle.loads(job.read_bytes())["submissions"])
for i, s in enumerate(students):
    if s.startswith("stuck"):
        if mode == "hang":
            time.sleep(600)
        sys.exit(3)  # the grading process dies
    (out / f".{i}.tmp").write_bytes(pickle.dumps({"student": s, "record": {"ok": s}}))
    (out / f".{i}.tmp").rename(out / f"{i}.pkl")
'''


@pytest.mark.parametrize("mode", ["hang", "die"])
def test_a_stuck_or_dying_grading_process_costs_only_its_submission(tmp_path, monkeypatch, mode):
    """A submission that keeps its grading process past the wall-clock limit is reported alone
    (hang); one whose grading process dies is graded again on its own (die); in both cases
    the rest of the shard goes on in a new process and every student comes back once."""
    import sys

    from rl101.instructor import grader

    script = tmp_path / "fake_shard.py"
    script.write_text(FAKE_SHARD)
    monkeypatch.setattr(grader, "SHARD_COMMAND", [sys.executable, str(script)])
    monkeypatch.setattr(grader, "SETUP_GRACE", 0)
    # the real command line ends with JOB OUT; the fake one also takes the mode
    import subprocess

    real_popen = subprocess.Popen

    def popen(cmd, *a, **k):
        return real_popen([*cmd, mode], *a, **k)

    monkeypatch.setattr("subprocess.Popen", popen)
    regraded = []
    monkeypatch.setattr(grader, "grade_one", lambda root, a, s, timeout: regraded.append(s)
                        or grader.Result(s, score=1.0))
    students = ["a", "b", "stuck", "x", "y"]
    for s in students:
        (tmp_path / "course" / "submitted" / s / "A").mkdir(parents=True)
        (tmp_path / "course" / "submitted" / s / "A" / "A.ipynb").write_text("{}")
    common = {"assignment": "A"}
    got = list(grader._local_shard(tmp_path, common, students, timeout=3))
    assert [g[0] for g in got] == students
    assert [g[1] for g in got if g[0] != "stuck"] == [{"ok": s} for s in students if s != "stuck"]
    stuck = next(g for g in got if g[0] == "stuck")
    if mode == "hang":
        assert stuck[1] is None and "stopped after 3 s" in stuck[2]
        assert regraded == []
    else:
        assert isinstance(stuck[1], grader.Result) and regraded == ["stuck"]
    assert not grader._LIVE


def test_only_the_slots_scratch_gradebooks_skip_fsync(tmp_path):
    """The worker's private gradebooks run with synchronous=OFF (nbgrader commits dozens of
    times per notebook); any other SQLite database in the process keeps SQLite's default."""
    from sqlalchemy import create_engine, text

    from rl101.instructor.cluster import _fast_private_gradebooks

    base = tmp_path / "rl101-grader"
    (base / "slot-0" / "course").mkdir(parents=True)
    (tmp_path / "course").mkdir()
    _fast_private_gradebooks(base)

    def synchronous(db):
        engine = create_engine(f"sqlite:///{db}")
        try:
            with engine.connect() as con:
                return con.execute(text("PRAGMA synchronous")).scalar()
        finally:
            engine.dispose()

    assert synchronous(base / "slot-0" / "course" / "gradebook.db") == 0
    assert synchronous(tmp_path / "course" / "gradebook.db") == 2  # FULL, the real gradebook
