"""Speed of ``rl101 similarity`` on a synthetic class (:mod:`rl101.instructor.similarity`).

Run ``python -m rl101.bench.similarity`` (``--students 50 200 500``, the default;
``--seed 0``). For each class size it writes a throwaway course with chapter 3's source
notebook (10 solution cells) and one submission per student, then times the whole report
(reading every notebook, fingerprinting, comparing with rl101 and between students, the HTML)
on one core and prints one table: students, solution cells, pairs of students that share a
fingerprint (the only ones compared: an inverted index finds them) out of all pairs, flagged
cases, seconds.

Every student's cells are random programs (statements drawn from templates of numpy code, in
random order and nesting), so independent students share only idioms; 15% of the students
paste rl101's reference into the ``policy_iteration`` or ``value_iteration`` cell (3% of
all cells), and 3% of the cells are copies of another student's cell with its
names changed, so the report has something to find.
"""

from __future__ import annotations

import argparse
import copy
import json
import shutil
import tempfile
import time
from pathlib import Path

import numpy as np

SLUG = "03-policy-iteration"

_FUNCS = ["zeros", "ones", "max", "argmax", "sum", "mean", "abs", "einsum", "where",
          "maximum", "minimum", "cumsum", "flatnonzero", "asarray", "array", "exp", "log",
          "clip", "full", "arange", "stack", "concatenate", "isclose", "all", "any", "eye"]
_ATTRS = ["shape", "size", "T", "max()", "sum(axis=1)", "copy()", "argmax(axis=1)",
          "astype(int)", "mean()", "ravel()"]
_OPS = ["+", "-", "*", "/", "@", "**", "//"]
_CMPS = ["<", ">", "<=", ">=", "==", "!="]


def _name(rng) -> str:
    return "".join(rng.choice(list("abcdefghijklmnopqrstuvwxyz"), size=rng.integers(1, 6)))


def random_cell(rng: np.random.Generator, *, n_statements: int = 14) -> str:
    """A random, syntactically valid body of numpy code (4 spaces deep, as in a function)."""
    lines, depth = [], 1
    names = [_name(rng) for _ in range(5)]
    for _ in range(n_statements):
        ind = "    " * depth
        v, w, x = (names[i] for i in rng.integers(len(names), size=3))
        kind = rng.integers(8)
        f, g = rng.choice(_FUNCS, size=2)
        op, cmp = rng.choice(_OPS), rng.choice(_CMPS)
        if kind == 0:
            lines.append(f"{ind}{v} = np.{f}({w} {op} {x}, axis={rng.integers(3)})")
        elif kind == 1:
            lines.append(f"{ind}{v}[{w}] {op}= {x}.{rng.choice(_ATTRS)} {op} {rng.random():.2f}")
        elif kind == 2:
            lines.append(f"{ind}{v}, {w} = np.{f}({x}), np.{g}({v}.{rng.choice(_ATTRS)})")
        elif kind == 3 and depth < 3:
            lines.append(f"{ind}for {v} in range({w}.shape[{rng.integers(2)}]):")
            depth += 1
            continue
        elif kind == 4 and depth < 3:
            lines.append(f"{ind}if {v} {cmp} {x} {op} {rng.integers(10)}:")
            depth += 1
            continue
        elif kind == 5:
            lines.append(f"{ind}{v} = {w}[{x} {cmp} {x}.{rng.choice(_ATTRS)}] {op} np.{f}({w})")
        elif kind == 6 and depth > 1:
            lines.append(f"{ind}{v} = np.{f}({w}, {x}) {op} {rng.integers(100)}")
            depth -= 1
            continue
        else:
            lines.append(f"{ind}{v} = {w} {op} np.{f}({x}.{rng.choice(_ATTRS)})")
        names.append(_name(rng))
    lines.append("    return " + names[0])
    return "\n".join(lines)


def _fill(source: str, body: str) -> str:
    """A source cell with its solution region replaced by ``body`` (markers dropped)."""
    from rl101.instructor.similarity import SOLUTION_BEGIN, SOLUTION_END

    out, skip = [], False
    for ln in source.splitlines():
        if SOLUTION_BEGIN in ln:
            out.append(body)
            skip = True
        elif SOLUTION_END in ln:
            skip = False
        elif not skip:
            out.append(ln)
    return "\n".join(out)


def _renamed(body: str, rng) -> str:
    """``body`` with every name of the random programs replaced (a copier's disguise)."""
    import io
    import keyword
    import tokenize

    from rl101.instructor.similarity import KEPT_NAMES

    new, out, prev = {}, [], ""
    for tok in tokenize.generate_tokens(io.StringIO(body).readline):
        s = tok.string
        if tok.type == tokenize.NAME and prev != "." and s not in KEPT_NAMES \
                and not keyword.iskeyword(s) and s != "axis":
            s = new.setdefault(s, f"{_name(rng)}_{len(new)}")
        out.append((tok.type, s))
        prev = tok.string
    return tokenize.untokenize(out)


def make_class(root: Path, n_students: int, *, rng: np.random.Generator) -> dict[str, int]:
    """Write ``course/source`` (chapter 3) and ``n_students`` submissions under ``root``;
    returns how many cells were planted as pastes of rl101 and as copies of a classmate."""
    from rl101.instructor.pipeline import repo_root

    src = repo_root() / "course" / "source" / SLUG
    shutil.copytree(src, root / "course" / "source" / SLUG)
    nb = json.loads((src / f"{SLUG}.ipynb").read_text())
    sol = [i for i, c in enumerate(nb["cells"])
           if c["metadata"].get("nbgrader", {}).get("solution")]
    # what a paster pastes: the body of rl101's policy_iteration and value_iteration
    import inspect

    from rl101 import dp

    pastes = {gid: inspect.getsource(f).split('"""', 2)[2] for gid, f in
              (("policy_iteration", dp.policy_iteration),
               ("value_iteration", dp.value_iteration))}
    gids = [nb["cells"][i]["metadata"]["nbgrader"]["grade_id"] for i in sol]
    bodies: dict[int, list[str]] = {}  # cell -> the random bodies written so far
    planted = {"pasted": 0, "copied": 0}
    for n in range(n_students):
        st = f"student{n:04d}"
        cells = []
        for j in range(len(sol)):
            u = rng.random()
            if u < 0.15 and gids[j] in pastes:  # 3% of all cells
                body = pastes[gids[j]]
                planted["pasted"] += 1
            elif u < 0.06 and bodies.get(j):  # a copy of a classmate's own work
                body = _renamed(bodies[j][rng.integers(len(bodies[j]))], rng)
                planted["copied"] += 1
            else:
                body = random_cell(rng)
                bodies.setdefault(j, []).append(body)
            cells.append(body)
        mine = copy.deepcopy(nb)
        for i, body in zip(sol, cells, strict=True):
            c = mine["cells"][i]
            c["source"] = _fill("".join(c["source"]), body)
        folder = root / "course" / "submitted" / st / SLUG
        folder.mkdir(parents=True)
        (folder / f"{SLUG}.ipynb").write_text(json.dumps(mine))
    return planted


def run(n_students: int, *, seed: int = 0) -> dict:
    """One row of the table: the report on a synthetic class of ``n_students``."""
    from rl101.instructor.similarity import run as similarity_run

    rng = np.random.default_rng(seed)
    with tempfile.TemporaryDirectory() as tmp:
        root = Path(tmp)
        planted = make_class(root, n_students, rng=rng)
        t0 = time.process_time()
        report = similarity_run(SLUG, root=root)
        seconds = time.process_time() - t0
    return {"students": report.students, "cells": report.cells,
            "pairs": report.pairs_compared,
            "all_pairs": n_students * (n_students - 1) // 2 * (report.cells // max(1, n_students)),
            "flagged": len(report.flagged), **planted, "seconds": seconds}


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m rl101.bench.similarity",
                                description=__doc__.split("\n")[0])
    p.add_argument("--students", type=int, nargs="+", default=[50, 200, 500])
    p.add_argument("--seed", type=int, default=0)
    args = p.parse_args(argv)
    head = ("students", "cells", "pairs compared", "of all pairs", "flagged",
            "planted (pasted + copied)", "CPU seconds")
    print(" | ".join(head))
    for n in args.students:
        r = run(n, seed=args.seed)
        row = (r["students"], r["cells"], r["pairs"], r["all_pairs"], r["flagged"],
               f"{r['pasted']} + {r['copied']}", f"{r['seconds']:.1f}")
        print(" | ".join(str(v).rjust(len(h)) for v, h in zip(row, head, strict=True)))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
