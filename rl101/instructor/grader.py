"""``rl101 grade ASSIGNMENT``: auto-grade every submission, robustly, and report.

For each ``course/submitted/<student>/<assignment>/``:

1. the notebook is checked before nbgrader sees it (valid JSON, valid nbformat); a broken file
   is reported and scored 0 without touching the others;
2. the good submissions are split into ``--jobs N`` shards, each graded by ONE fresh Python
   process (``python -m rl101.instructor.cluster shard``) that runs nbgrader's ``Autograde``
   and ``GenerateFeedback`` in-process for each of its students in turn, in a private course
   copy with its own gradebook (:func:`rl101.instructor.cluster.grade_shard`, as on a Dask
   worker): nbgrader starts once per shard instead of once per submission. Student code runs
   in the sandboxed kernel; an infinite loop, a memory bomb or a dying kernel costs only its
   cell (nbgrader's cell time limit, the sandbox's memory limit and
   :class:`rl101.instructor.nbgrader_ext.ResilientExecute`); a submission that keeps the
   grading process busy beyond the wall-clock limit (``timeout``) is stopped alone and the
   rest of its shard goes on in a new process; a grading process that dies has that one
   submission graded again on its own (one ``nbgrader autograde`` process, :func:`grade_one`);
3. as each student is done, this process swaps the autograded notebook and feedback into
   ``course/autograded`` and ``course/feedback`` and writes the scores into the gradebook
   (one transaction; this process is the only writer), then reads the result back: score,
   cells that timed out, cells with errors, dead kernels, restored cells and integrity flags.

The grades go to ``course/grades-ASSIGNMENT.csv`` (feedback has the hidden tests stripped).
Re-running is idempotent: every step overwrites.

``--workers N`` (a local Dask cluster) and ``--scheduler tcp://HOST:PORT`` (a running one) grade
shards of students in worker processes instead, nbgrader running in-process there; see
:mod:`rl101.instructor.cluster`. The results, the CSV and the summary are the same.
"""

from __future__ import annotations

import csv
import json
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

import nbformat
from tqdm.auto import tqdm

from rl101.instructor.pipeline import generate_release, nbgrader, repo_root


@dataclass
class Result:
    student: str
    score: float = 0.0
    max_score: float = 0.0
    timeouts: int = 0
    errors: int = 0
    dead_kernels: int = 0
    flags: list[str] = field(default_factory=list)
    problems: list[str] = field(default_factory=list)
    seconds: float = 0.0

    @property
    def status(self) -> str:
        if self.problems:
            return "problem"
        return "flagged" if self.flags else "ok"


def check_notebook(path: Path) -> str | None:
    """Why ``path`` cannot be graded, or ``None`` if it can."""
    try:
        raw = path.read_text(encoding="utf-8")
    except UnicodeDecodeError:
        return "the notebook is not UTF-8 text"
    try:
        json.loads(raw)
    except json.JSONDecodeError as exc:
        return f"the notebook is not valid JSON (line {exc.lineno}, column {exc.colno}: {exc.msg})"
    try:
        nb = nbformat.reads(raw, as_version=4)
        nbformat.validate(nb)
    except Exception as exc:  # noqa: BLE001 - any malformed notebook
        return f"the notebook is not a valid Jupyter notebook ({type(exc).__name__}: {exc})"[:300]
    return None


def _read_back(root: Path, assignment: str, res: Result) -> None:
    from nbgrader.api import Gradebook, MissingEntry

    course = root / "course"
    db_url = _db_url(root)
    with Gradebook(db_url) as gb:
        try:
            sub = gb.find_submission(assignment, res.student)
        except MissingEntry:
            res.problems.append("no grades recorded")
            return
        res.score, res.max_score = float(sub.score), float(sub.max_score)
    for nb_path in (course / "autograded" / res.student / assignment).glob("*.ipynb"):
        nb = nbformat.read(nb_path, as_version=4)
        info = nb.metadata.get("rl101", {})
        res.flags += [f"{f['cell']}:{f['line']} {f['reason']}" for f in info.get("integrity", [])]
        res.dead_kernels += len(info.get("killed_cells", {}))
        for cell in nb.cells:
            for out in cell.get("outputs", []):
                if out.get("output_type") != "error":
                    continue
                if out.get("ename") == "CellTimeoutError":
                    res.timeouts += 1
                else:
                    res.errors += 1
        if info.get("restored_cells"):
            res.flags.append(f"deleted cells restored: {', '.join(info['restored_cells'])}")
        # the submission's cells against the release (StructureCheck): a flag, not a score
        res.flags += [f"structure: {s}" for s in info.get("structure", [])
                      if not str(s).startswith("cells deleted")]
        # a set-up cell that failed in the kernel: the notebook could not be graded fairly
        res.problems += [p for p in info.get("problems", []) if p not in res.problems]


def _db_url(root: Path) -> str:
    import os

    return os.environ.get("RL101_DB_URL", f"sqlite:///{root / 'course' / 'gradebook.db'}")


def precheck(root: Path, assignment: str, student: str) -> str | None:
    """Why ``student``'s submission cannot be autograded, or ``None``."""
    folder = root / "course" / "submitted" / student / assignment
    expected = assignment + ".ipynb"
    nb_path = folder / expected
    if not nb_path.exists():
        found = sorted(p.name for p in folder.glob("*.ipynb"))
        return f"no {expected} in the submission (found {found or 'nothing'})"
    return check_notebook(nb_path)


def grade_one(root: Path, assignment: str, student: str, *, timeout: float) -> Result:
    res = Result(student)
    t0 = time.perf_counter()
    why = precheck(root, assignment, student)
    if why:
        res.problems.append(why)
        # make sure the gradebook knows this student got nothing, and drop stale results
        _zero(root, assignment, student, res)
        res.seconds = time.perf_counter() - t0
        return res
    for attempt in range(3):
        try:
            proc = nbgrader(root, "autograde", assignment, "--student", student, "--force",
                            "--log-level=WARN", check=False, timeout=timeout)
        except Exception as exc:  # noqa: BLE001 - subprocess timeout
            res.problems.append(f"autograde stopped after {timeout:.0f} s ({type(exc).__name__})")
            break
        if proc.returncode == 0:
            break
        if "database is locked" in proc.stderr and attempt < 2:
            time.sleep(1 + attempt)
            continue
        tail = [ln for ln in proc.stderr.splitlines() if "ERROR" in ln or "Error" in ln][-3:]
        res.problems.append("autograde failed: " + (" | ".join(tail) or proc.stderr[-300:]))
        break
    _read_back(root, assignment, res)
    res.seconds = time.perf_counter() - t0
    return res


def _zero(root: Path, assignment: str, student: str, res: Result) -> None:
    from nbgrader.api import Gradebook, MissingEntry

    with Gradebook(_db_url(root)) as gb:
        try:
            a = gb.find_assignment(assignment)
        except MissingEntry:
            return
        res.max_score = float(a.max_score)
        gb.update_or_create_student(student)
        try:
            gb.remove_submission(assignment, student)
        except MissingEntry:
            pass


_PREFLIGHT_OK: set[tuple[str, str]] = set()


def preflight(root: Path) -> None:
    """Refuse to grade (``SystemExit``, with the reason) when grading could only give zeros.

    * The grading process must import the course's own ``rl101`` (``ROOT/rl101`` where the
      course has one): a course graded from a copy while the virtual environment's editable
      install points at another checkout would compare every student against other tests.
    * A sandboxed kernel, started with the course's configuration, must import ``rl101``, its
      grading helpers and the kernel side of the data link (:mod:`rl101._remote`) from the
      package's path: a kernel that cannot gives every student 0 "with problems".

    Checked once per process and course.
    """
    import os

    import rl101

    mine = Path(rl101.__path__[0]).resolve()
    course_pkg = root / "rl101"
    if course_pkg.is_dir() and course_pkg.resolve() != mine:
        raise SystemExit(
            f"rl101 grade: this course's package is {course_pkg.resolve()}, but this Python "
            f"imports rl101 from {mine}: the tests would not be the course's. Install the "
            f"course's checkout (pip install -e {root}) or run its own virtual environment.")
    from traitlets.config.loader import PyFileConfigLoader

    cfg = PyFileConfigLoader("nbgrader_config.py", path=str(root / "course")).load_config()
    kernel = cfg.Execute.get("kernel_name") or "python3"
    key = (str(root.resolve()), str(kernel))
    if key in _PREFLIGHT_OK:
        return
    import shutil
    import tempfile

    from jupyter_client.manager import start_new_kernel

    cwd = tempfile.mkdtemp(prefix="rl101-preflight-")
    lines: list[str] = []

    def hook(msg):
        if msg.get("msg_type") == "stream":
            lines.append(msg["content"].get("text", ""))
        elif msg.get("msg_type") == "error":
            lines.append(f"{msg['content'].get('ename')}: {msg['content'].get('evalue')}")

    why = None
    try:
        km, kc = start_new_kernel(kernel_name=kernel, startup_timeout=90, cwd=cwd)
    except Exception as exc:  # noqa: BLE001 - any reason the kernel does not start
        shutil.rmtree(cwd, ignore_errors=True)
        raise SystemExit(f"rl101 grade: the grading kernel {kernel!r} does not start ({exc}); "
                         "see rl101 sandbox-check") from None
    try:
        kc.execute_interactive(
            "import os, rl101, rl101.grading, rl101._remote; print(rl101.__path__[0])",
            timeout=60, output_hook=hook)
        seen = "".join(lines).strip()
        if os.path.realpath(seen) != str(mine) and seen != str(mine):
            why = seen or "no output"
    except Exception as exc:  # noqa: BLE001 - a timeout
        why = f"{type(exc).__name__}: {exc}"
    finally:
        kc.stop_channels()
        km.shutdown_kernel(now=True)
        shutil.rmtree(cwd, ignore_errors=True)
    if why is not None:
        raise SystemExit(
            f"rl101 grade: the sandboxed kernel does not import this course's rl101 from {mine} "
            f"({why[-300:]}); every student would get 0. Check the sandbox's mounts: "
            "python -m rl101.instructor.sandbox mounts --course-root course")
    _PREFLIGHT_OK.add(key)


class GradeRun(list):
    """The :class:`Result` list of one run, plus what happened on the way (``notes``) and, on a
    cluster, the per-submission time breakdown (``timings``: student -> seconds by phase)."""

    def __init__(self, results=(), notes=(), timings=None):
        super().__init__(results)
        self.notes = list(notes)
        self.timings = dict(timings or {})
        self.shards: list[dict] = []  # on a cluster: one entry per shard (worker, seconds)


def grade(assignment: str, *, root: Path | None = None, jobs: int = 1, timeout: float = 900,
          feedback: bool = True, students: list[str] | None = None,
          progress: bool = True, workers: int | None = None, scheduler: str | None = None,
          shard_size: int | None = None, connect_timeout: float = 8) -> GradeRun:
    """Grade every submission of ``assignment``; returns one :class:`Result` per student.

    ``workers`` / ``scheduler``: grade on a local / existing Dask cluster
    (:mod:`rl101.instructor.cluster`); otherwise ``jobs`` processes on this machine.
    """
    root = root or repo_root()
    course = root / "course"
    if not (course / "source" / assignment / f"{assignment}.ipynb").exists():
        raise SystemExit(f"rl101 grade: no assignment {assignment!r} in {course / 'source'}")
    preflight(root)
    client = cluster = None
    if workers or scheduler:
        from rl101.instructor.cluster import connect

        # connect before writing anything: an unreachable scheduler is an error, not a mess
        client, cluster = connect(scheduler, workers, connect_timeout=connect_timeout)
    try:
        # the gradebook must know the assignment and its cells: generate_assignment unless the
        # release is current and the gradebook holds it (idempotent; see generate_release)
        generate_release(root, [assignment])
        sub_root = course / "submitted"
        found = sorted(p.parent.name for p in sub_root.glob(f"*/{assignment}") if p.is_dir())
        students = students or found
        if client is not None:
            run = _grade_dask(client, root, assignment, students, feedback=feedback,
                              progress=progress, shard_size=shard_size)
        else:
            run = _grade_local(root, assignment, students, jobs=jobs, timeout=timeout,
                               feedback=feedback, progress=progress, shard_size=shard_size)
    finally:
        if client is not None:
            client.close()
        if cluster is not None:
            cluster.close()
    write_csv(course / f"grades-{assignment}.csv", assignment, run)
    return run


def _common(root: Path, assignment: str, feedback: bool) -> dict:
    """What every shard of ``assignment`` needs besides its submissions (see
    :func:`rl101.instructor.cluster.grade_shard`)."""
    import os

    from rl101.instructor import cluster as cl

    course = root / "course"
    timeout = os.environ.get("RL101_CELL_TIMEOUT")
    return {"assignment": assignment, "config": (course / "nbgrader_config.py").read_bytes(),
            "source": cl.read_tree(course / "source" / assignment), "feedback": feedback,
            "cell_timeout": int(timeout) if timeout else None}


def _precheck_all(root: Path, assignment: str, students: list[str],
                  results: list[Result]) -> list[str]:
    """The students whose notebook can be graded; the others are zeroed into ``results``."""
    good = []
    for s in students:
        why = precheck(root, assignment, s)
        if why:
            res = Result(s, problems=[why])
            _zero(root, assignment, s, res)
            results.append(res)
        else:
            good.append(s)
    return good


def _local_shard(root: Path, common: dict, shard: list[str], *, timeout: float):
    """Grade ``shard`` in ONE fresh Python process (``python -m rl101.instructor.cluster
    shard``: nbgrader in-process, started once for the shard), yielding ``(student, record or
    None, problem or None)`` as each student is done.

    The wall-clock limit ``timeout`` applies to each submission, as when each had its own
    process: if no student finishes within it, the process is stopped, the student it was
    grading is reported (autograde stopped), and the rest of the shard goes on in a new process.
    If the process dies otherwise, the student it was grading is graded again on its own
    (:func:`grade_one`, its own nbgrader process) and the rest go on in a new process.
    """
    import os
    import pickle
    import shutil
    import subprocess
    import tempfile

    from rl101.instructor import cluster as cl
    from rl101.instructor.pipeline import tools_path

    assignment = common["assignment"]
    course = root / "course"
    todo = sorted(shard)
    while todo:
        work = Path(tempfile.mkdtemp(prefix="rl101-shard-"))
        try:
            subs = {s: cl.read_tree(course / "submitted" / s / assignment) for s in todo}
            (work / "job.pkl").write_bytes(pickle.dumps(
                {"common": common, "submissions": subs, "name": f"local-{todo[0]}"}))
            (work / "out").mkdir()
            env = {**os.environ, "PATH": tools_path()}
            log = (work / "log").open("wb")
            proc = subprocess.Popen([*SHARD_COMMAND, str(work / "job.pkl"), str(work / "out")],
                                    stdout=log, stderr=subprocess.STDOUT, env=env,
                                    start_new_session=True)
            _LIVE.add(proc)
            done = 0
            # the first student also waits for the slot's set-up (generate_assignment)
            deadline = time.monotonic() + timeout + SETUP_GRACE
            stopped = False
            while True:
                finished = proc.poll() is not None
                while (work / "out" / f"{done}.pkl").exists():
                    got = pickle.loads((work / "out" / f"{done}.pkl").read_bytes())
                    yield got["student"], got["record"], None
                    done += 1
                    deadline = time.monotonic() + timeout
                if finished or done == len(todo):
                    break
                if time.monotonic() > deadline:
                    stopped = True
                    _stop(proc)
                    break
                time.sleep(0.2)
            proc.wait()
            _LIVE.discard(proc)
            log.close()
            if done == len(todo):
                return
            current, todo = todo[done], todo[done + 1:]
            if stopped:
                yield current, None, f"autograde stopped after {timeout:.0f} s (TimeoutExpired)"
            else:
                tail = (work / "log").read_text(errors="replace")[-300:]
                print(f"rl101 grade: the grading process died while grading {current} "
                      f"(exit {proc.returncode}); grading it again on its own\n{tail}")
                yield current, grade_one(root, assignment, current, timeout=timeout), None
        finally:
            shutil.rmtree(work, ignore_errors=True)


#: the single-machine grading process: ``SHARD_COMMAND JOB_FILE OUT_DIR``
SHARD_COMMAND = [sys.executable, "-m", "rl101.instructor.cluster", "shard"]
#: seconds a grading process may take to set up (generate_assignment) before its first student
SETUP_GRACE = 120

#: the shard processes running now (stopped when ``grade`` is interrupted)
_LIVE: set = set()


def _stop(proc) -> None:
    import os
    import signal
    import subprocess

    for sig, wait in ((signal.SIGTERM, 10), (signal.SIGKILL, 30)):
        try:
            os.killpg(proc.pid, sig)
        except ProcessLookupError:
            return
        try:
            proc.wait(wait)
            return
        except subprocess.TimeoutExpired:
            continue


def _grade_local(root: Path, assignment: str, students: list[str], *, jobs: int,
                 timeout: float, feedback: bool, progress: bool,
                 shard_size: int | None = None) -> GradeRun:
    """Grade on this machine: ``jobs`` grading processes at once, each grading a shard of
    students with nbgrader in-process (as a Dask worker does, :mod:`rl101.instructor.cluster`),
    so nbgrader starts once per shard, not once per submission. This process alone writes the
    gradebook, one transaction per submission, as results arrive."""
    import queue
    import threading

    db_url = _db_url(root)
    results: list[Result] = []
    good = _precheck_all(root, assignment, students, results)
    common = _common(root, assignment, feedback)
    jobs = max(1, jobs)
    size = shard_size or max(1, -(-len(good) // jobs))
    shards = [good[i::jobs] for i in range(jobs)] if shard_size is None else \
        [good[i:i + size] for i in range(0, len(good), size)]
    shards = [sh for sh in shards if sh]
    timings = {}
    bar = tqdm(total=len(students), initial=len(results), desc=f"grading {assignment}",
               unit="submission", disable=not progress)
    inbox: queue.Queue = queue.Queue()
    todo = list(shards)
    lock = threading.Lock()

    def worker() -> None:
        while True:
            with lock:
                if not todo:
                    break
                shard = todo.pop(0)
            sent = set()
            try:
                for item in _local_shard(root, common, shard, timeout=timeout):
                    inbox.put(item)
                    sent.add(item[0])
            except Exception as exc:  # noqa: BLE001 - never stop the batch
                for s in shard:
                    if s not in sent:
                        inbox.put((s, None, f"grader error: {exc}"[:300]))
        inbox.put(None)

    threads = [threading.Thread(target=worker, daemon=True) for _ in range(min(jobs, len(shards)))]
    for t in threads:
        t.start()
    running = len(threads)
    seen: set[str] = set()
    try:
        _collect(root, assignment, inbox, running, seen, results, timings, db_url, feedback, bar)
    except BaseException:
        # Ctrl-C: stop the grading processes (their kernels go with them); every submission
        # written so far was written in one transaction, the others are as they were
        with lock:
            todo.clear()
        for proc in list(_LIVE):
            _stop(proc)
        raise
    bar.close()
    results.sort(key=lambda r: r.student)
    return GradeRun(results, timings=timings)


def _collect(root, assignment, inbox, running, seen, results, timings, db_url, feedback, bar):
    """Write the results of the grading processes as they arrive (this thread only)."""
    while running:
        item = inbox.get()
        if item is None:
            running -= 1
            continue
        student, rec, problem = item
        if student in seen:
            continue
        seen.add(student)
        if isinstance(rec, Result):
            results.append(rec)
        elif rec is None:
            res = Result(student, problems=[problem])
            _read_back(root, assignment, res)
            results.append(res)
        else:
            t0 = time.perf_counter()
            results.append(_apply(root, assignment, student, rec, db_url, feedback=feedback))
            timings[student] = dict(rec["timing"], client_write=time.perf_counter() - t0)
        bar.update(1)


def _grade_dask(client, root: Path, assignment: str, students: list[str], *, feedback: bool,
                progress: bool, shard_size: int | None) -> GradeRun:
    import uuid
    from concurrent.futures import CancelledError

    from distributed import as_completed as dask_completed

    from rl101.instructor import cluster as cl

    course = root / "course"
    db_url = _db_url(root)
    results: list[Result] = []
    good = _precheck_all(root, assignment, students, results)
    common = _common(root, assignment, feedback)
    n_workers = max(1, len(client.scheduler_info(n_workers=-1).get("workers", {})))
    token = f"rl101-{assignment}-{uuid.uuid4().hex[:8]}"
    futures = {}

    def send(name: str, shard: list[str]) -> None:
        subs = {s: cl.read_tree(course / "submitted" / s / assignment) for s in shard}
        fut = client.submit(cl.grade_shard, common, subs, name, key=name, pure=False)
        futures[fut] = (name, shard)
        pending.add(fut)

    pending = dask_completed()
    for i, shard in enumerate(cl.shards_of(good, n_workers, shard_size)):
        send(f"{token}-shard-{i}", shard)
    notes, timings, shards, resent = [], {}, [], {}
    bar = tqdm(total=len(students), initial=len(results), desc=f"grading {assignment}",
               unit="submission", disable=not progress)
    try:
        for fut in pending:
            name, shard = futures[fut]
            try:
                out = fut.result()
            except CancelledError as exc:
                # the client lost its scheduler connection (Dask cancels every future then):
                # once reconnected, send the shard again, at most twice
                base = name.split("-resent")[0]
                resent[base] = resent.get(base, 0) + 1
                if resent[base] <= 2 and _reconnected(client):
                    notes.append(f"{base} ({', '.join(shard)}) sent again: {exc}"[:300])
                    send(f"{base}-resent{resent[base]}", shard)
                    continue
                exc_text = f"{type(exc).__name__}: {exc}"
            except Exception as exc:  # noqa: BLE001 - a lost shard must not stop the others
                exc_text = f"{type(exc).__name__}: {exc}"
            else:
                exc_text = None
            if exc_text is not None:
                msg = f"not graded: the shard failed on the cluster ({exc_text})"
                results += [Result(s, problems=[msg[:300]]) for s in shard]
                notes.append(f"{name} ({', '.join(shard)}) failed: {exc_text}")
                bar.update(len(shard))
                continue
            shards.append({"shard": name, "worker": out["worker"], "seconds": out["seconds"],
                           "setup_seconds": out["setup_seconds"], "fresh": out["fresh_slot"]})
            for s in shard:
                rec = out["students"][s]
                t0 = time.perf_counter()
                results.append(_apply(root, assignment, s, rec, db_url, feedback=feedback))
                timings[s] = dict(rec["timing"], shard=name, worker=out["worker"],
                                  client_write=time.perf_counter() - t0)
                bar.update(1)
    finally:
        bar.close()
        for fut in futures:
            fut.cancel()
    starts = cl.shard_events(client, token)
    for name, shard in futures.values():
        where = starts.get(name, [])
        if len(where) > 1:
            notes.append(f"{name} ({', '.join(shard)}) was started {len(where)} times "
                         f"(on {', '.join(where)}): a worker was lost, the shard was graded "
                         "again elsewhere and written once")
    results.sort(key=lambda r: r.student)
    run = GradeRun(results, notes, timings)
    run.shards = shards
    return run


def _reconnected(client, wait: float = 60) -> bool:
    """Whether the client is (again) connected to its scheduler, waiting up to ``wait`` s."""
    deadline = time.monotonic() + wait
    while client.status != "running":
        if client.status in ("closing", "closed") or time.monotonic() > deadline:
            return False
        time.sleep(0.5)
    return True


def _apply(root: Path, assignment: str, student: str, rec: dict, db_url: str, *,
           feedback: bool) -> Result:
    """Write one student's returned files, then their scores (one transaction)."""
    from rl101.instructor.cluster import replace_tree, store_scores

    course = root / "course"
    res = Result(student)
    if not rec["success"]:
        tail = [ln for ln in rec["log"].splitlines() if "ERROR" in ln or "Error" in ln][-3:]
        res.problems.append("autograde failed: " + (" | ".join(tail) or rec["log"][-300:]))
    if rec["autograded"]:
        replace_tree(course / "autograded" / student / assignment, rec["autograded"])
    if feedback and rec["feedback"]:
        replace_tree(course / "feedback" / student / assignment, rec["feedback"])
    if rec["scores"] is not None:
        store_scores(db_url, assignment, student, rec["scores"])
    _read_back(root, assignment, res)
    res.seconds = rec["timing"]["total"]
    return res


def write_csv(path: Path, assignment: str, results: list[Result]) -> None:
    with path.open("w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(["assignment", "student", "score", "max_score", "timeouts", "errors",
                    "dead_kernels", "integrity_flags", "problems"])
        for r in results:
            w.writerow([assignment, r.student, f"{r.score:g}", f"{r.max_score:g}", r.timeouts,
                        r.errors, r.dead_kernels, " | ".join(r.flags), " | ".join(r.problems)])


def summary_table(results: list[Result]) -> str:
    head = ["student", "score", "timeouts", "errors", "dead kernels", "integrity flags",
            "problems", "time"]
    rows = [[r.student, f"{r.score:g} / {r.max_score:g}", str(r.timeouts), str(r.errors),
             str(r.dead_kernels), "; ".join(r.flags)[:70] or "-",
             "; ".join(r.problems)[:70] or "-", f"{r.seconds:.1f} s"] for r in results]
    widths = [max(len(h), *(len(row[i]) for row in rows)) if rows else len(h)
              for i, h in enumerate(head)]
    def line(cells):
        return "| " + " | ".join(c.ljust(w) for c, w in zip(cells, widths, strict=True)) + " |"

    out = [line(head), "|" + "|".join("-" * (w + 2) for w in widths) + "|"]
    out += [line(r) for r in rows]
    return "\n".join(out)


def similarity_summary(assignment: str, *, root: Path | None = None,
                       students: list[str] | None = None) -> str:
    """The summary's similarity section (:mod:`rl101.instructor.similarity`): one line per
    flagged case, and the report in ``course/similarity/``. It only ever reports: a failure
    here is one line, never a failed grading run, and no grade changes."""
    try:
        from rl101.instructor.similarity import run

        report = run(assignment, root=root or repo_root(), students=students)
    except Exception as exc:  # noqa: BLE001 - a flag, never a failure of grading
        return f"\nsimilarity: not computed ({type(exc).__name__}: {exc})"[:300]
    lines = [f"similarity: cannot read {p}" for p in report.problems] + report.lines()
    lines.append(f"similarity: {len(report.flagged)} flagged case(s); report in "
                 f"course/similarity/{assignment}.html")
    return "\n" + "\n".join(lines)
