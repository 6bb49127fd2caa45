"""Grading benchmark: how many sandboxed notebooks a minute, and where the time goes.

    python -m rl101.bench.grading --n 60

Builds a throw-away copy of the course, hands in N synthetic submissions split over chapters 2
and 5 (solutions, typical wrong answers from ``tests/banks``, blank release notebooks, broken
files), and grades them all, feedback included, with

* ``per-process``: the old single-machine path, for comparison: one ``nbgrader autograde``
  process per submission (:func:`rl101.instructor.grader.grade_one`), then one
  ``nbgrader generate_feedback``;
* ``sequential``: ``rl101 grade`` as on one machine (one grading process, nbgrader in-process,
  started once for the batch);
* ``jobs 2``: the same, two grading processes (a shard of students each);
* ``dask 1 worker``: a local Dask cluster of one worker process (shards graded in-process:
  the per-notebook overhead without parallelism);
* ``dask 2 workers``: a real ``dask scheduler`` and two ``dask worker`` processes over TCP on
  127.0.0.1 (``--scheduler``).

It prints notebooks per minute, the per-notebook overhead (wall time beyond the notebook's own
cell execution, per core), the speed-up, the overhead breakdown of the shard path (kernel start
and stop, nbgrader, feedback, the client's write) and a projection to 2,000 notebooks on 100
cores. Every mode must give the same grades (checked).
"""

from __future__ import annotations

import argparse
import csv
import os
import shutil
import signal
import socket
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import nbformat

CHAPTERS = ("02-policy-evaluation", "05-q-learning-sarsa")
BANKS = {"02-policy-evaluation": "b02_policy_evaluation", "05-q-learning-sarsa":
         "b05_q_learning_sarsa"}


def _workspace(repo: Path, dest: Path, chapters=CHAPTERS) -> Path:
    for name in ("_config.yml", "_toc.yml"):
        shutil.copy2(repo / name, dest / name)
    (dest / "course").mkdir()
    shutil.copy2(repo / "course" / "nbgrader_config.py", dest / "course" / "nbgrader_config.py")
    for a in chapters:
        shutil.copytree(repo / "course" / "source" / a, dest / "course" / "source" / a)
    return dest


def make_submissions(root: Path, repo: Path, n: int,
                     chapters=CHAPTERS) -> dict[str, list[str]]:
    """``n`` submissions over the chapters: 50 % solutions, 30 % bank wrong answers, 10 %
    blank, 10 % broken files. Returns chapter -> students."""
    sys.path.insert(0, str(repo / "tests"))
    import importlib

    from conftest import solved_notebook, submit

    out = {}
    for k, a in enumerate(chapters):
        bank = importlib.import_module(f"banks.{BANKS[a]}")
        release = nbformat.read(root / "course" / "release" / a / f"{a}.ipynb", 4)
        count = n // len(chapters) + (1 if k < n % len(chapters) else 0)
        students = []
        for i in range(count):
            kind = ["sol", "wrong", "sol", "wrong", "sol", "blank", "sol", "wrong", "sol",
                    "broken"][i % 10]
            s = f"{kind}-{i:03d}"
            if kind == "sol":
                submit(root, a, s, solved_notebook(root, a))
            elif kind == "wrong":
                gid, _why, source = bank.WRONG[i % len(bank.WRONG)]
                submit(root, a, s, solved_notebook(root, a, {gid: source}))
            elif kind == "blank":
                submit(root, a, s, release)
            else:
                submit(root, a, s, raw='{"cells": [ {"cell_type": "code", ')
            students.append(s)
        out[a] = students
    return out


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


class LocalDask:
    """``dask scheduler`` + ``workers`` x ``dask worker`` processes over TCP on 127.0.0.1.

    They are started by their full path with the environment's ``bin`` folder *not* on
    ``PATH``, as a job script on a cluster starts them (no activated venv): the workers must
    find nbgrader's tools themselves."""

    def __init__(self, workers: int):
        self.address = f"tcp://127.0.0.1:{_free_port()}"
        bindir = str(Path(sys.executable).parent)
        exe = str(Path(bindir) / "dask")
        port = self.address.rsplit(":", 1)[1]
        path = os.pathsep.join(p for p in os.environ.get("PATH", os.defpath).split(os.pathsep)
                               if p and p != bindir)
        quiet = {"stdout": subprocess.DEVNULL, "stderr": subprocess.DEVNULL,
                 "start_new_session": True, "env": {**os.environ, "PATH": path}}
        self.procs = [subprocess.Popen([exe, "scheduler", "--host", "127.0.0.1", "--port", port,
                                        "--no-dashboard"], **quiet)]
        self.procs += [subprocess.Popen([exe, "worker", self.address, "--nthreads", "1",
                                         "--host", "127.0.0.1", "--no-dashboard"], **quiet)
                       for _ in range(workers)]
        from distributed import Client

        with Client(self.address, timeout=120) as c:
            c.wait_for_workers(workers, timeout=300)

    def close(self) -> None:
        for p in reversed(self.procs):
            if p.poll() is None:
                os.killpg(p.pid, signal.SIGTERM)
        for p in self.procs:
            try:
                p.wait(30)
            except subprocess.TimeoutExpired:
                os.killpg(p.pid, signal.SIGKILL)


def _grades(root: Path, chapters=CHAPTERS) -> list[tuple]:
    rows = []
    for a in chapters:
        with (root / "course" / f"grades-{a}.csv").open() as fh:
            rows += [tuple(r) for r in csv.reader(fh)]
    return sorted(rows)


def kernel_start_seconds(root: Path, repeats: int = 3) -> tuple[float, float]:
    """Median wall time to start the course's sandboxed kernel, run one statement and stop it,
    and the CPU seconds that took (the launcher, bwrap and the kernel)."""
    import resource

    from jupyter_client.manager import start_new_kernel
    from traitlets.config.loader import PyFileConfigLoader

    cfg = PyFileConfigLoader("nbgrader_config.py", path=str(root / "course")).load_config()
    times, cpu = [], []
    for _ in range(repeats):
        cwd = tempfile.mkdtemp(prefix="rl101-bench-")
        r0 = resource.getrusage(resource.RUSAGE_CHILDREN)
        t0 = time.perf_counter()
        km, kc = start_new_kernel(kernel_name=cfg.Execute.kernel_name, startup_timeout=120,
                                  cwd=cwd)
        kc.execute_interactive("1", timeout=60, output_hook=lambda m: None)
        kc.stop_channels()
        km.shutdown_kernel(now=True)
        times.append(time.perf_counter() - t0)
        r1 = resource.getrusage(resource.RUSAGE_CHILDREN)
        cpu.append(r1.ru_utime + r1.ru_stime - r0.ru_utime - r0.ru_stime)
        shutil.rmtree(cwd, ignore_errors=True)
    return statistics.median(times), statistics.median(cpu)


def nbgrader_start_seconds(root: Path, repeats: int = 3) -> float:
    """Median wall time of ``nbgrader`` doing nothing: start-up, imports, the course config."""
    from rl101.instructor.pipeline import nbgrader

    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        nbgrader(root, "db", "student", "list", "--log-level=ERROR")
        times.append(time.perf_counter() - t0)
    return statistics.median(times)


def _grader_cpu() -> float:
    """CPU seconds of this process and its finished children on the grader's side (nbgrader,
    the shard processes, the kernel launchers; the kernels inside bubblewrap's PID namespace
    are not reaped through this chain, so their own CPU is not counted; a Dask worker's CPU
    is not counted either)."""
    import resource

    me = resource.getrusage(resource.RUSAGE_SELF)
    kids = resource.getrusage(resource.RUSAGE_CHILDREN)
    return me.ru_utime + me.ru_stime + kids.ru_utime + kids.ru_stime


def _grade_per_process(root: Path, assignment: str) -> None:
    """The old single-machine path: ``nbgrader autograde`` in its own process per submission,
    then ``generate_feedback`` and the CSV (what ``rl101 grade`` did before shards)."""
    from rl101.instructor.grader import grade_one, write_csv
    from rl101.instructor.pipeline import generate_release, nbgrader

    generate_release(root, [assignment])
    students = sorted(p.parent.name for p in (root / "course" / "submitted").glob(
        f"*/{assignment}") if p.is_dir())
    results = [grade_one(root, assignment, s, timeout=900) for s in students]
    nbgrader(root, "generate_feedback", assignment, "--force", "--log-level=ERROR", check=False)
    write_csv(root / "course" / f"grades-{assignment}.csv", assignment, results)


def run(n: int, modes: list[str], keep: Path | None = None, chapters=CHAPTERS) -> str:
    from rl101.instructor.grader import grade
    from rl101.instructor.pipeline import generate_release, repo_root

    repo = repo_root()
    tmp = Path(tempfile.mkdtemp(prefix="rl101-bench-grading-"))
    root = _workspace(repo, tmp, chapters)
    generate_release(root, list(chapters))
    students = make_submissions(root, repo, n, chapters)
    n_graded = sum(len(v) for v in students.values())
    rows, reference, timings, client_writes, setups = [], None, {}, [], []
    os.environ.setdefault("RL101_CELL_TIMEOUT", "60")
    for mode in modes:
        cluster = LocalDask(2) if mode == "dask2" else None
        cores = {"proc": 1, "seq": 1, "jobs2": 2, "dask1": 1, "dask2": 2}[mode]
        t0, cpu0 = time.perf_counter(), _grader_cpu()
        try:
            for a in chapters:
                if mode == "proc":
                    _grade_per_process(root, a)
                    continue
                kw = {"seq": {}, "jobs2": {"jobs": 2}, "dask1": {"workers": 1},
                      "dask2": {"scheduler": cluster.address if cluster else None}}[mode]
                res = grade(a, root=root, progress=False, **kw)
                if res.timings:
                    timings.update({(a, s): t for s, t in res.timings.items()})
                    setups += [sh["setup_seconds"] for sh in res.shards if sh["fresh"]]
                    client_writes += [t["client_write"] for t in res.timings.values()]
        finally:
            if cluster:
                cluster.close()
        wall, cpu = time.perf_counter() - t0, _grader_cpu() - cpu0
        grades = _grades(root, chapters)
        same = "reference" if reference is None else ("same" if grades == reference else "DIFFER")
        if same == "DIFFER":
            only = sorted(set(grades) ^ set(reference))
            print(f"{mode}: grades differ from the first mode's:", *only, sep="\n  ",
                  file=sys.stderr)
        reference = reference or grades
        rows.append((mode, cores, wall, same, cpu))
    # the notebooks' own execution (cells) from the shard path, per graded (non-broken) notebook
    cells = [t["cells"] for t in timings.values()]
    own = statistics.mean(cells) if cells else float("nan")
    executed = sum(1 for a in chapters for s in students[a] if not s.startswith("broken"))
    names = {"proc": "one nbgrader process per submission (old path)",
             "seq": "rl101 grade (sequential, one grading process)", "jobs2": "--jobs 2",
             "dask1": "Dask, 1 worker (local cluster)", "dask2": "Dask, 2 workers (TCP)"}
    base = next((w for m, _c, w, _s, _cpu in rows if m in ("proc", "seq")), rows[0][2])
    out = [f"Grading benchmark: {n_graded} submissions of {', '.join(chapters)} "
           f"({executed} executed, {n_graded - executed} broken files); "
           f"{os.cpu_count()} CPUs, load average {os.getloadavg()[0]:.1f} at the end",
           "", "| mode | cores | wall (s) | notebooks/min | s per notebook per core | "
           "overhead per notebook (s/core) | grader CPU per notebook (s) | speed-up | grades |",
           "|---|---|---|---|---|---|---|---|---|"]
    for mode, cores, wall, same, cpu in rows:
        per_core = wall * cores / n_graded
        overhead = (wall * cores - own * executed) / n_graded
        out.append(f"| {names[mode]} | {cores} | {wall:.0f} | {60 * n_graded / wall:.1f} | "
                   f"{per_core:.1f} | {overhead:.1f} | {cpu / n_graded:.2f} | {base / wall:.2f}x | "
                   f"{same} |")
    if timings:
        t = list(timings.values())
        mean = {k: statistics.mean(x[k] for x in t) for k in
                ("total", "autograde", "execute", "cells", "kernel", "feedback",
                                                       "cpu_grader", "cpu_kernel")}
        write = statistics.mean(client_writes)
        out += ["", f"Shard path, per executed notebook (mean of {len(t)}, every mode but "
                "the old one): "
                f"own cell execution {mean['cells']:.2f} s; overhead in the grading loop "
                f"{mean['total'] - mean['cells']:.2f} s = kernel start + stop in the sandbox "
                f"{mean['kernel']:.2f} s + nbgrader autograde besides execution "
                f"{mean['autograde'] - mean['execute']:.2f} s; feedback "
                f"{mean['feedback']:.2f} s, in a thread beside the next notebook (what it does "
                "not hide shows in the table's wall-clock overhead); the client's write (files + "
                f"one gradebook transaction) {write:.3f} s, serial on the client. CPU time "
                f"(load-independent): {mean['cpu_grader']:.2f} s in the worker process per "
                "notebook (nbgrader besides execution, and the feedback thread; the sandboxed "
                "kernel's own CPU is not visible from there)."]
        ks, ks_cpu = kernel_start_seconds(root)
        ns = nbgrader_start_seconds(root)
        out += [f"Reference: sandboxed kernel start + one statement + stop {ks:.2f} s wall, "
                f"{ks_cpu:.2f} s CPU (median of 3); `nbgrader` start-up with the course config "
                "(a no-op command) "
                f"{ns:.2f} s, paid per submission by the one-process path, once per shard "
                "by the Dask path."]
        d2 = next((r for r in rows if r[0] == "dask2"), None) or rows[-1]
        core_s = d2[2] * d2[1] / n_graded
        t_2000 = 2000 * core_s / 100
        serial = 2000 * write
        out += ["", f"Projection to 2,000 notebooks on 100 cores (this mix, this machine's "
                f"per-core speed): {core_s:.1f} core-s per notebook -> {t_2000 / 60:.1f} min of "
                f"grading if the 100 workers stay busy, + {serial / 60:.1f} min of client writes "
                f"(serial, overlapping the grading as results arrive: a bound only if it exceeds "
                f"it), + one slot set-up per worker and chapter (generate_assignment in the "
                + (f"worker: {statistics.mean(setups):.1f} s)" if setups else "worker: reused "
                   "here, slots kept from an earlier run)") + ". Limits: "
                "the client's serial writes "
                "(files and one transaction per submission); transfers of ~0.3 MB per "
                "submission (notebook + feedback HTML) through the client; the scheduler "
                "(~1 ms per task, 250 shard tasks of 8: negligible); the longest shard "
                "(tail: shards of <= 8 notebooks, the last ones finish alone)."]
    text = "\n".join(out)
    if keep:
        shutil.copytree(root, keep, dirs_exist_ok=True)
    shutil.rmtree(tmp, ignore_errors=True)
    return text


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m rl101.bench.grading",
                                     description=__doc__.split("\n\n")[0])
    parser.add_argument("--n", type=int, default=60, help="submissions in all (default 60)")
    parser.add_argument("--modes", default="proc,seq,jobs2,dask1,dask2",
                        help="comma-separated: proc, seq, jobs2, dask1, dask2")
    parser.add_argument("--chapters", default=",".join(CHAPTERS),
                        help="comma-separated assignments (default: chapters 2 and 5)")
    parser.add_argument("--keep", type=Path, help="copy the graded course here")
    args = parser.parse_args(argv)
    chapters = tuple(args.chapters.split(","))
    unknown = set(chapters) - set(BANKS)
    if unknown:
        parser.error(f"no bank for {sorted(unknown)}; choose from {sorted(BANKS)}")
    print(run(args.n, args.modes.split(","), args.keep, chapters))
    return 0


if __name__ == "__main__":
    sys.exit(main())
