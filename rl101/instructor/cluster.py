"""Grading on a Dask cluster: shards of students, no shared file system, one gradebook writer.

``rl101 grade A --workers N`` starts a local Dask cluster of N worker processes;
``rl101 grade A --scheduler tcp://HOST:PORT`` sends the work to a running one (``dask scheduler``
plus ``dask worker`` processes, or a SLURM/PBS cluster started with ``dask-jobqueue``).

How a class is graded:

1. The client (the machine with the course) connects first: a scheduler that does not answer
   within ``connect_timeout`` seconds is a clear error, and nothing has been written yet.
2. It checks every notebook (:func:`rl101.instructor.grader.check_notebook`) and splits the good
   submissions into **shards** of a few students. A shard is one Dask task: the submission
   files travel as bytes with the course's ``nbgrader_config.py`` and the assignment's source
   files, so the workers need no shared file system.
3. A worker (:func:`grade_shard`) builds a private course directory in its temp dir (one
   *slot* per concurrent shard on that machine, reused), runs ``generate_assignment`` once per
   slot into a private SQLite gradebook, then, **in its own Python process**, nbgrader's
   ``Autograde`` and ``GenerateFeedback`` converters for each student of the shard. nbgrader's
   start-up (imports, config, exporters) is paid once per shard instead of once per
   submission. A student's feedback is made in a thread while the next student's kernel
   starts and runs (the grading process mostly waits on the kernel then), with one HTML
   exporter per shard, and the slot's scratch gradebook commits without fsync
   (:func:`_fast_private_gradebooks`). Student code still runs in the course's kernel, i.e.
   the bubblewrap sandbox that ``nbgrader_config.py`` names (``Execute.kernel_name``), with
   its time and memory limits and :class:`~rl101.instructor.nbgrader_ext.ResilientExecute`.
4. The worker returns, per student, the autograded files, the feedback HTML and the scores it
   read from its private gradebook (auto scores, comments, late penalty, timestamp).
5. **Only the client writes the real gradebook** (SQLite or PostgreSQL), from those scores,
   through nbgrader's ORM, one transaction per submission, after the submission's files have
   been swapped into ``course/autograded`` and ``course/feedback``. Why the client and not the
   workers: the workers then need no database credentials and no route to the database (a
   SLURM node often has neither), the sandboxed kernel never runs next to a gradebook
   connection, SQLite stays usable as the default, and a result is written exactly once even
   when Dask runs a task twice (a worker that died after finishing). The writes are short:
   one transaction of a few dozen rows per submission.

Faults: a worker that dies mid-shard loses nothing, since the scheduler re-runs the task
elsewhere and only the result that reaches the client is written; every shard start is logged
as a Dask event, so the run can say which shards were graded more than once and where. Writes
replace the earlier result (idempotent); an interrupted run leaves every submission either as it
was or fully regraded.
"""

from __future__ import annotations

import contextlib
import fcntl
import functools
import hashlib
import logging
import os
import shutil
import tempfile
import threading
import time
import uuid
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

from nbgrader.preprocessors import NbGraderPreprocessor

EVENT_TOPIC = "rl101-grading"
_PROCESS_LOCK = threading.Lock()  # nbgrader's converters chdir(): one shard per process


# ---------------------------------------------------------------------------------------------
# files <-> bytes
# ---------------------------------------------------------------------------------------------

def read_tree(folder: Path, ignore=(".ipynb_checkpoints", "__pycache__")) -> dict[str, bytes]:
    """Every file under ``folder`` as ``{relative posix path: bytes}``."""
    out = {}
    if not folder.is_dir():
        return out
    for p in sorted(folder.rglob("*")):
        rel = p.relative_to(folder)
        if p.is_file() and not any(part in ignore for part in rel.parts):
            out[rel.as_posix()] = p.read_bytes()
    return out


def write_tree(folder: Path, files: dict[str, bytes]) -> None:
    for rel, data in files.items():
        target = (folder / rel).resolve()
        if not target.is_relative_to(folder.resolve()):
            raise ValueError(f"refusing to write {rel!r} outside {folder}")
        target.parent.mkdir(parents=True, exist_ok=True)
        target.write_bytes(data)


def replace_tree(folder: Path, files: dict[str, bytes]) -> None:
    """Make ``folder`` hold exactly ``files``: written beside it, then swapped in by rename."""
    folder.parent.mkdir(parents=True, exist_ok=True)
    new = folder.with_name(f".{folder.name}.new-{uuid.uuid4().hex[:8]}")
    old = folder.with_name(f".{folder.name}.old-{uuid.uuid4().hex[:8]}")
    write_tree(new, files)
    if folder.exists():
        folder.rename(old)
    new.rename(folder)
    shutil.rmtree(old, ignore_errors=True)


# ---------------------------------------------------------------------------------------------
# the worker side
# ---------------------------------------------------------------------------------------------

class _Clock(NbGraderPreprocessor):
    """Records when execution starts and ends, and the cells' own execution time (kernel
    start-up is what lies between). Only the shard path inserts it, around the Execute step."""

    marks: dict = {}
    label = "start"

    def preprocess(self, nb, resources):
        marks = type(self).marks
        marks[self.label] = time.perf_counter()
        if self.label == "end":
            from datetime import datetime

            own = 0.0
            for cell in nb.cells:
                ex = cell.get("metadata", {}).get("execution", {})
                a, b = ex.get("iopub.execute_input"), ex.get("shell.execute_reply")
                if a and b:
                    own += (datetime.fromisoformat(b.replace("Z", "+00:00"))
                            - datetime.fromisoformat(a.replace("Z", "+00:00"))).total_seconds()
            marks["cells"] = own
        return nb, resources


class _ClockStart(_Clock):
    label = "start"


class _ClockEnd(_Clock):
    label = "end"


@contextlib.contextmanager
def _slot(base: Path, tag: str = ""):
    """A private course directory under ``base``, locked for this shard (reused later).

    A free slot already prepared for ``tag`` (:func:`_source_tag`) is taken first, so that
    shards of several assignments graded on one machine do not keep re-preparing each other's.
    """
    base.mkdir(parents=True, exist_ok=True)
    existing = sorted((d for d in base.glob("slot-*") if d.name[5:].isdigit()),
                      key=lambda d: int(d.name[5:]))
    ready = [d for d in existing if _marker_text(d / "course") == tag]
    for d in [*ready, *(base / f"slot-{i}" for i in range(1024))]:
        d.mkdir(exist_ok=True)
        fh = open(d / ".lock", "w")
        try:
            fcntl.flock(fh, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            fh.close()
            continue
        try:
            yield d
        finally:
            fcntl.flock(fh, fcntl.LOCK_UN)
            fh.close()
        return
    raise RuntimeError(f"no free grading slot under {base}")


def _load_config(course: Path, cell_timeout: int | None):
    from traitlets.config.loader import PyFileConfigLoader

    cfg = PyFileConfigLoader("nbgrader_config.py", path=str(course)).load_config()
    # the private gradebook, whatever RL101_DB_URL says on this machine
    cfg.CourseDirectory.root = str(course)
    cfg.CourseDirectory.db_url = f"sqlite:///{course / 'gradebook.db'}"
    if cell_timeout is not None:
        cfg.Execute.timeout = int(cell_timeout)
    pps = list(cfg.Autograde.autograde_preprocessors)
    at = next((i for i, pp in enumerate(pps) if "Execute" in getattr(pp, "__name__", str(pp))), 0)
    cfg.Autograde.autograde_preprocessors = [*pps[:at], _ClockStart, pps[at], _ClockEnd,
                                             *pps[at + 1:]]
    # the notebook is finished when the kernel is stopped: no need to wait for a graceful exit
    cfg.NotebookClient.shutdown_kernel = "immediate"
    cfg.Application.log_level = "WARN"
    return cfg


def _run(app_cls, cfg, assignment: str, student: str = "*", **traits) -> dict:
    from nbgrader.coursedir import CourseDirectory
    from nbgrader.utils import capture_log

    coursedir = CourseDirectory(config=cfg)
    coursedir.assignment_id, coursedir.student_id = assignment, student
    app = app_cls(coursedir=coursedir, config=cfg)
    for k, v in traits.items():
        setattr(app, k, v)
    return capture_log(app)


def _scores(course: Path, assignment: str, student: str) -> dict | None:
    from nbgrader.api import Gradebook, MissingEntry

    with Gradebook(f"sqlite:///{course / 'gradebook.db'}") as gb:
        try:
            sub = gb.find_submission(assignment, student)
        except MissingEntry:
            return None
        return {
            "timestamp": sub.timestamp.isoformat() if sub.timestamp else None,
            "notebooks": {nb.name: {
                "grades": {g.name: g.auto_score for g in nb.grades},
                "comments": {c.name: c.auto_comment for c in nb.comments},
                "late_penalty": nb.late_submission_penalty,
            } for nb in sub.notebooks},
        }


def _source_tag(common: dict) -> str:
    """What a slot's course is prepared from: the assignment's source files and the config."""
    digest = hashlib.sha256()
    for rel, data in sorted(common["source"].items()):
        digest.update(rel.encode() + b"\0" + data)
    digest.update(common["config"])
    return digest.hexdigest()


def _marker_text(course: Path) -> str | None:
    try:
        return (course / ".rl101-source").read_text()
    except OSError:
        return None


def _prepare(course: Path, common: dict) -> tuple[object, bool]:
    """Lay out the slot's course for ``common``; reuse its gradebook when nothing changed."""
    tag = _source_tag(common)
    marker = course / ".rl101-source"
    fresh = _marker_text(course) != tag
    for sub in ("submitted", "autograded", "feedback"):
        shutil.rmtree(course / sub, ignore_errors=True)
    if fresh:
        shutil.rmtree(course, ignore_errors=True)
        course.mkdir(parents=True)
        (course / "nbgrader_config.py").write_bytes(common["config"])
        write_tree(course / "source" / common["assignment"], common["source"])
    cfg = _load_config(course, common.get("cell_timeout"))
    if fresh:
        from nbgrader.converters import GenerateAssignment

        res = _run(GenerateAssignment, cfg, common["assignment"], force=True)
        if not res["success"]:
            raise RuntimeError("generate_assignment failed on the worker:\n"
                               + res.get("error", "") + res.get("log", ""))
        marker.write_text(tag)
    # WAL: the feedback thread reads the private gradebook while the next student's autograde
    # writes it; with WAL neither waits for the other (the setting stays in the file)
    import sqlite3

    with contextlib.closing(sqlite3.connect(course / "gradebook.db")) as db:
        db.execute("PRAGMA journal_mode=WAL")
    _fast_private_gradebooks(course.parent.parent)
    return cfg, fresh


_FAST_UNDER: set[str] = set()


def _fast_private_gradebooks(base: Path) -> None:
    """No fsync for the slots' private gradebooks under ``base`` (``PRAGMA synchronous=OFF``
    on every SQLite connection nbgrader opens to them in this process).

    nbgrader commits dozens of times per notebook; on this machine's disk a commit with
    SQLite's defaults costs ~20 ms (0.5 s per notebook). A slot's gradebook is scratch: the
    scores are read back from it and sent to the client, which alone writes the real gradebook
    (with its durable defaults); after a crash the slot is prepared again.
    """
    import sqlite3

    from sqlalchemy import event
    from sqlalchemy.pool import Pool

    root = os.path.realpath(base)
    if not _FAST_UNDER:
        def on_connect(dbapi_connection, _record) -> None:
            if not isinstance(dbapi_connection, sqlite3.Connection):
                return
            rows = dbapi_connection.execute("PRAGMA database_list").fetchall()
            path = os.path.realpath(rows[0][2]) if rows and rows[0][2] else ""
            if any(path.startswith(r + os.sep) for r in _FAST_UNDER):
                dbapi_connection.execute("PRAGMA synchronous=OFF")

        event.listen(Pool, "connect", on_connect)
    _FAST_UNDER.add(root)


def _cpu() -> tuple[float, float]:
    """CPU seconds (user + system) of this process and of its finished children (kernels)."""
    import resource

    me = resource.getrusage(resource.RUSAGE_SELF)
    kids = resource.getrusage(resource.RUSAGE_CHILDREN)
    return me.ru_utime + me.ru_stime, kids.ru_utime + kids.ru_stime


def grade_shard(common: dict, submissions: dict[str, dict[str, bytes]], shard: str = "",
                on_result=None) -> dict:
    """Grade one shard of students in this process; return files and scores as plain data.

    ``common``: ``assignment``, ``config`` (bytes of nbgrader_config.py), ``source``
    ({path: bytes} of the assignment's source folder), ``feedback`` (bool), ``cell_timeout``.
    ``submissions``: student -> {path: bytes} of ``submitted/<student>/<assignment>/``, graded
    in sorted order; ``on_result(student, record)`` is called as each one is done.
    """
    from nbgrader.converters import Autograde

    from rl101.instructor.pipeline import ensure_tools_on_path

    # nbgrader runs `alembic` from PATH; a worker started by its full path from a job script
    # (no activated venv) would fail every gradebook it opens
    ensure_tools_on_path()
    # the slot's new gradebook without an `alembic` subprocess (6.6 s of CPU each)
    from rl101.instructor import fast_gradebook_creation

    fast_gradebook_creation()
    where = f"{os.uname().nodename}:{os.getpid()}"
    with contextlib.suppress(Exception):
        from distributed import get_worker

        worker = get_worker()
        where = worker.address
        worker.log_event(EVENT_TOPIC, {"shard": shard, "worker": where, "pid": os.getpid(),
                                       "students": sorted(submissions)})
    assignment = common["assignment"]
    base = Path(tempfile.gettempdir()) / f"rl101-grader-{os.getuid()}"
    t_shard = time.perf_counter()
    out = {"worker": where, "pid": os.getpid(), "students": {}}
    want_feedback = common.get("feedback", True)
    with _PROCESS_LOCK, _slot(base, _source_tag(common)) as slot, \
            ThreadPoolExecutor(1, thread_name_prefix="rl101-feedback") as pool:
        course = slot / "course"
        t0 = time.perf_counter()
        cfg, fresh = _prepare(course, common)
        out["setup_seconds"] = time.perf_counter() - t0
        out["fresh_slot"] = fresh
        # nbgrader's converters chdir() to the course root and back: staying there for the whole
        # shard makes those chdirs no-ops, so that the feedback thread and the next student's
        # autograde cannot pull the working directory from under each other.
        cwd = os.getcwd()
        os.chdir(course)
        done = []   # one future per student, in order (a single feedback thread: FIFO)

        def finish(student: str, rec: dict, with_feedback: bool) -> None:
            # in the feedback thread: this student's feedback, then its record goes out at
            # once (not after the next student's autograde: a next notebook that hangs until
            # the per-submission timeout must not hold back, or be blamed on, this one)
            t_fb = 0.0
            if with_feedback:
                rec["feedback_ok"], t_fb = _feedback(cfg, assignment, student)
            rec["timing"]["feedback"] = t_fb
            rec["feedback"] = read_tree(course / "feedback" / student / assignment)
            for sub in ("submitted", "autograded", "feedback"):
                shutil.rmtree(course / sub / student, ignore_errors=True)
            out["students"][student] = rec
            if on_result is not None:
                on_result(student, rec)

        try:
            for student, files in sorted(submissions.items()):
                t0 = time.perf_counter()
                cpu0 = _cpu()
                write_tree(course / "submitted" / student / assignment, files)
                _Clock.marks = {}
                res = _run(Autograde, cfg, assignment, student, force=True,
                           create_student=True)
                t1 = time.perf_counter()
                cpu1 = _cpu()
                marks = dict(_Clock.marks)
                execute = marks.get("end", t1) - marks.get("start", t1)
                rec = {
                    "success": bool(res["success"]),
                    "log": (res.get("error") or "")[-1500:] + (res.get("log") or "")[-1500:],
                    "feedback_ok": True,
                    "autograded": read_tree(course / "autograded" / student / assignment),
                    "scores": _scores(course, assignment, student),
                    "timing": {"total": t1 - t0, "autograde": t1 - t0, "execute": execute,
                               "cells": marks.get("cells", 0.0),
                               "kernel": max(0.0, execute - marks.get("cells", 0.0)),
                               "cpu_grader": cpu1[0] - cpu0[0],
                               "cpu_kernel": cpu1[1] - cpu0[1]},
                }
                for fut in done:   # a failure in the feedback thread stops the shard
                    if fut.done():
                        fut.result()
                # the feedback runs while the next student's kernel starts and executes (the
                # grading process mostly waits on the kernel then)
                done.append(pool.submit(finish, student, rec, want_feedback and res["success"]))
            for fut in done:
                fut.result()
        finally:
            # queued records still go out (the executor waits for them), then back to cwd
            pool.shutdown(wait=True)
            os.chdir(cwd)
    out["seconds"] = time.perf_counter() - t_shard
    return out


_FEEDBACK_LOG = logging.getLogger("rl101.instructor.feedback")
_FEEDBACK_LOG.propagate = False


_SHARED_EXPORTER: list = []   # [(config, exporter)] of the last feedback run in this process


@functools.cache
def _feedback_app_class():
    """nbgrader's ``GenerateFeedback`` with one HTML exporter per process and config: the
    feedback template is compiled once per shard instead of once per student (nbconvert
    exporters are made to convert many notebooks; nbgrader builds a new one per run, and the
    template is compiled on first use)."""
    from nbgrader.converters import GenerateFeedback

    class SharedExporterFeedback(GenerateFeedback):
        shard_config = None   # the shard's config object: the key of the shared exporter

        def convert_notebooks(self) -> None:
            if not _SHARED_EXPORTER or _SHARED_EXPORTER[0][0] is not self.shard_config:
                _SHARED_EXPORTER[:] = [(self.shard_config, self.exporter)]
            self.exporter = _SHARED_EXPORTER[0][1]
            super().convert_notebooks()

    return SharedExporterFeedback


def _feedback(cfg, assignment: str, student: str) -> tuple[bool, float]:
    """Generate one student's feedback (in the shard's feedback thread): (success, seconds)."""
    from nbgrader.coursedir import CourseDirectory
    from nbgrader.utils import capture_log

    t = time.perf_counter()
    coursedir = CourseDirectory(config=cfg)
    coursedir.assignment_id, coursedir.student_id = assignment, student
    app = _feedback_app_class()(coursedir=coursedir, config=cfg, log=_FEEDBACK_LOG)
    app.shard_config = cfg
    app.force = True
    res = capture_log(app)
    return bool(res["success"]), time.perf_counter() - t


def _main_shard(job_file: Path, out_dir: Path) -> int:
    """``python -m rl101.instructor.cluster shard JOB OUT``: the single-machine path.

    ``JOB`` is a pickle of ``{"common", "submissions", "name"}`` (see :func:`grade_shard`);
    each student's record is written to ``OUT/<i>.pkl`` (i = the student's index in sorted
    order) as soon as it is graded, by rename, so that the parent sees every finished student
    even if this process is stopped in the middle of the next one.
    """
    import pickle
    import signal

    def stop(signum, frame):  # SIGTERM from the parent: shut the kernel down on the way out
        raise KeyboardInterrupt(f"signal {signum}")

    signal.signal(signal.SIGTERM, stop)
    job = pickle.loads(job_file.read_bytes())
    order = sorted(job["submissions"])

    def save(student: str, rec: dict) -> None:
        tmp = out_dir / f".{order.index(student)}.tmp"
        tmp.write_bytes(pickle.dumps({"student": student, "record": rec}))
        tmp.rename(out_dir / f"{order.index(student)}.pkl")

    out = grade_shard(job["common"], job["submissions"], job.get("name", ""), on_result=save)
    info = {k: v for k, v in out.items() if k != "students"}
    tmp = out_dir / ".shard.tmp"
    tmp.write_bytes(pickle.dumps(info))
    tmp.rename(out_dir / "shard.pkl")
    return 0


# ---------------------------------------------------------------------------------------------
# the client side
# ---------------------------------------------------------------------------------------------

def store_scores(db_url: str, assignment: str, student: str, scores: dict) -> None:
    """Write one student's auto scores into the gradebook in ONE transaction.

    Same rules as nbgrader's ``SaveAutoGrades``: the submission and its rows are created if
    missing, ``auto_score`` and ``auto_comment`` are replaced, a manual score is kept and then
    marks the grade for review.
    """
    from nbgrader.api import (
        Comment,
        Grade,
        Gradebook,
        MissingEntry,
        Student,
        SubmittedAssignment,
        SubmittedNotebook,
    )
    from nbgrader.utils import parse_utc

    with Gradebook(db_url) as gb:
        db = gb.db
        try:
            if db.query(Student).filter(Student.id == student).one_or_none() is None:
                db.add(Student(id=student))
                db.flush()
            try:
                sub = gb.find_submission(assignment, student)
            except MissingEntry:
                with db.no_autoflush:  # the rows are linked first, then added together
                    sub = SubmittedAssignment(assignment=gb.find_assignment(assignment),
                                              student=db.get(Student, student))
                    for notebook in sub.assignment.notebooks:
                        nb = SubmittedNotebook(notebook=notebook, assignment=sub)
                        for cell in notebook.grade_cells:
                            Grade(cell_id=cell.id, notebook=nb)
                        for cell in [*notebook.solution_cells, *notebook.task_cells]:
                            Comment(cell_id=cell.id, notebook=nb)
                        for cell in notebook.task_cells:
                            Grade(cell_id=cell.id, notebook=nb)
                    db.add(sub)
                db.flush()
            sub.timestamp = parse_utc(scores["timestamp"]) if scores.get("timestamp") else None
            for nb in sub.notebooks:
                got = scores["notebooks"].get(nb.name, {})
                for g in nb.grades:
                    g.auto_score = got.get("grades", {}).get(g.name, 0.0)
                    g.needs_manual_grade = g.manual_score is not None or g.auto_score is None
                for c in nb.comments:
                    c.auto_comment = got.get("comments", {}).get(c.name)
                nb.late_submission_penalty = got.get("late_penalty")
            db.commit()
        except BaseException:
            db.rollback()
            raise


def connect(scheduler: str | None, workers: int | None, *, connect_timeout: float = 8):
    """A Dask client (and the LocalCluster it owns, or ``None``).

    ``connect_timeout`` bounds only the first connection to ``scheduler``; afterwards Dask's
    own (longer) timeouts apply, so a loaded machine does not drop a working connection.
    """
    import dask
    from distributed import Client, LocalCluster

    if scheduler:
        try:
            with dask.config.set({"distributed.comm.timeouts.connect": f"{connect_timeout}s"}):
                return Client(scheduler, timeout=connect_timeout), None
        except (OSError, TimeoutError) as exc:
            raise SystemExit(f"rl101 grade: the Dask scheduler {scheduler} did not answer within "
                             f"{connect_timeout:g} s ({type(exc).__name__}: {exc}); nothing was "
                             "graded or written") from None
    cluster = LocalCluster(n_workers=workers, threads_per_worker=1, processes=True,
                           host="127.0.0.1", dashboard_address="127.0.0.1:0")
    return Client(cluster, timeout=max(connect_timeout, 60)), cluster


def shards_of(students: list[str], n_workers: int, shard_size: int | None) -> list[list[str]]:
    """Split students into shards: about 4 per worker for balance, at most 8 students each
    (a lost worker costs at most one shard of re-grading)."""
    if not students:
        return []
    size = shard_size or max(1, min(8, -(-len(students) // (4 * max(1, n_workers)))))
    return [students[i:i + size] for i in range(0, len(students), size)]


def shard_events(client, token: str) -> dict[str, list[str]]:
    """shard name -> the workers that started it (from the Dask event log)."""
    starts: dict[str, list[str]] = {}
    with contextlib.suppress(Exception):
        for _t, msg in client.get_events(EVENT_TOPIC):
            if isinstance(msg, dict) and str(msg.get("shard", "")).startswith(token):
                starts.setdefault(msg["shard"], []).append(msg["worker"])
    return starts


if __name__ == "__main__":
    import sys

    if len(sys.argv) != 4 or sys.argv[1] != "shard":
        sys.exit("usage: python -m rl101.instructor.cluster shard JOB_FILE OUT_DIR")
    sys.exit(_main_shard(Path(sys.argv[2]), Path(sys.argv[3])))
