"""The mutation report of the deep learners' training loops (issue 18): which one-line changes
of a loop, or of a unit it calls, the fast tests fail to notice.

Run mutmut 3 (a dev dependency; ``[tool.mutmut]`` in ``pyproject.toml`` selects the tests:
``tests/test_learners.py``, ``tests/test_deep_layer.py`` and a few fast ``tests/test_dqn.py``
tests of dqn()'s loop) on a seeded sample of the mutants
of the functions in :data:`SAMPLE`, then print the table by function (the first run generates
every mutant of the configured files, which takes minutes: mutmut needs them to number them)::

    # the first run: generate the mutants (and run one), one OpenMP thread (mutmut forks)
    OMP_NUM_THREADS=1 MKL_NUM_THREADS=1 mutmut run "rl101.dqn.x_dqn__mutmut_1" --max-children 1
    nice -n 19 python -m rl101.bench.mutation --run      # mutmut on the sample, then the table
    nice -n 19 python -m rl101.bench.mutation --run --only rl101.dqn.x_dqn   # one function
    python -m rl101.bench.mutation                       # the table of the last run
    python -m rl101.bench.mutation --survivors           # and each surviving mutant's diff

Counts per function: mutants generated and run, killed (a test failed, or it timed out),
survived, and "no tests" (no selected test calls the function). mutmut reads its results
from ``mutants/`` (git-ignored) in the working directory.
"""

from __future__ import annotations

import argparse
import json
import os
import re
import subprocess
import sys
from collections import Counter, defaultdict
from pathlib import Path

#: the training loops and the units they call, and how many of each function's mutants to
#: run: a seeded sample (every mutant of a loop costs one run of the tests that call it, a few
#: CPU-seconds each; all 2,300 mutants of these loops would take hours on two cores)
SAMPLE = {
    "rl101.ac.episodic.x__deck_update": 15,        # reinforce_with_critic's update
    "rl101.ac.episodic.x__episode_learner": 15,    # one_step_actor_critic's loop
    "rl101.ac.onpolicy.x__on_policy": 20,          # ppo and a2c
    "rl101.ac.sac.x_sac": 15,
    "rl101.alphazero.training.x_self_play": 15,
    "rl101.pg.x_reinforce": 15,
    "rl101.fa.control.x_semi_gradient_sarsa": 10,
    "rl101._units.x_returns_to_go": 10,
    "rl101._units.x_sample_index": 5,
    "rl101._deep.x_value_loss": 5,
    # dqn()'s loop: its behavioural tests in test_learners and the focused dqn tests that
    # [tool.mutmut] adds to the selection (the loop replayed from the units, the switches):
    # a few CPU-seconds per mutant instead of the ~40 of all of test_dqn. (count, seed): drawn
    # from its own generator, so that its sample does not depend on the others' mutant
    # counts and it can run alone (--only)
    "rl101.dqn.x_dqn": (40, 8),
}
SEED = 18
#: the functions of the table (all of SAMPLE)
TARGETS = tuple(f + "__mutmut_*" for f in SAMPLE)


def sample(mutants: Path = Path("mutants"), seed: int = SEED,
           only: set[str] | None = None) -> list[str]:
    """The seeded sample of mutant names: ``k`` of function ``f``'s mutants for each entry
    ``f: k`` of :data:`SAMPLE`, drawn without replacement by one
    ``np.random.default_rng(seed)`` in the order of :data:`SAMPLE`; an entry ``f: (k, s)``
    draws from its own ``np.random.default_rng(s)``. ``only``: the sample of these functions
    alone (the same names as in the whole sample)."""
    import numpy as np

    counts = Counter()
    for meta in mutants.rglob("*.py.meta"):
        for key in json.loads(meta.read_text()).get("exit_code_by_key", {}):
            counts[re.sub(r"__mutmut_\d+$", "", key)] += 1
    shared = np.random.default_rng(seed)
    # the shared sequence is drawn only when a function that uses it is wanted
    need_shared = only is None or any(not isinstance(SAMPLE[f], tuple) for f in only)
    names = []
    for function, spec in SAMPLE.items():
        k, own = spec if isinstance(spec, tuple) else (spec, None)
        if (own is None and not need_shared) or (own is not None and only
                                                  and function not in only):
            continue
        n = counts[function]
        if n == 0:
            raise SystemExit(f"no mutants of {function}: run mutmut once to generate them")
        rng = shared if own is None else np.random.default_rng(own)
        idx = np.sort(rng.choice(np.arange(1, n + 1), size=min(k, n), replace=False))
        if only is None or function in only:
            names += [f"{function}__mutmut_{i}" for i in idx]
    return names


_STATUS = {1: "killed", 3: "killed", 0: "survived", 5: "no tests", 33: "no tests",
           36: "timeout", -24: "timeout", 24: "timeout", 152: "timeout", 255: "timeout",
           None: "not run"}


def results(mutants: Path = Path("mutants")) -> dict[str, Counter]:
    """{function: Counter(status)} from mutmut's ``*.meta`` files."""
    out: dict[str, Counter] = defaultdict(Counter)
    for meta in mutants.rglob("*.py.meta"):
        data = json.loads(meta.read_text())
        for key, code in data.get("exit_code_by_key", {}).items():
            function = re.sub(r"__mutmut_\d+$", "", key)
            out[function][_STATUS.get(code, "suspicious")] += 1
    return out


def _selected(function: str) -> bool:
    from fnmatch import fnmatch

    return any(fnmatch(function + "__mutmut_1", t) for t in TARGETS)


def table(res: dict[str, Counter]) -> str:
    """One row per function: mutants run (killed + survived + timeout), the counts, the
    score (killed + timeout) / run; "not run" mutants (outside the sample) are left out."""
    rows = [("function", "run", "killed", "survived", "no tests", "timeout", "score")]
    total = Counter()
    for function in sorted(f for f in res if _selected(f)):
        c = res[function]
        run = c["killed"] + c["survived"] + c["timeout"]
        if not run and not c["no tests"]:
            continue
        total += c
        score = f"{100 * (c['killed'] + c['timeout']) / run:.0f} %" if run else "-"
        rows.append((function.replace(".x_", ".", 1).replace("ǁ", "."), str(run),
                     str(c["killed"]), str(c["survived"]), str(c["no tests"]),
                     str(c["timeout"]), score))
    run = total["killed"] + total["survived"] + total["timeout"]
    rows.append(("total", str(run), str(total["killed"]), str(total["survived"]),
                 str(total["no tests"]), str(total["timeout"]),
                 f"{100 * (total['killed'] + total['timeout']) / run:.0f} %" if run else "-"))
    widths = [max(len(r[i]) for r in rows) for i in range(len(rows[0]))]
    lines = ["| " + " | ".join(v.ljust(w) for v, w in zip(r, widths, strict=True)) + " |"
             for r in rows]
    lines.insert(1, "|" + "|".join("-" * (w + 2) for w in widths) + "|")
    return "\n".join(lines)


def survivors(mutants: Path = Path("mutants")) -> list[str]:
    names = []
    for meta in mutants.rglob("*.py.meta"):
        data = json.loads(meta.read_text())
        names += [k for k, code in data.get("exit_code_by_key", {}).items()
                  if code == 0 and _selected(re.sub(r"__mutmut_\d+$", "", k))]
    return sorted(names)


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--run", action="store_true", help="run mutmut on TARGETS first")
    parser.add_argument("--survivors", action="store_true", help="show each survivor's diff")
    parser.add_argument("--only", metavar="FUNCTION", action="append",
                        help="with --run: only this function's part of the sample (a key of "
                             "SAMPLE, e.g. rl101.dqn.x_dqn; repeatable)")
    args = parser.parse_args(argv)
    if args.only and not set(args.only) <= set(SAMPLE):
        parser.error(f"--only takes keys of SAMPLE: {', '.join(SAMPLE)}")
    if args.run:
        names = sample(only=set(args.only) if args.only else None)
        # mutmut forks a child per mutant; torch's OpenMP pool, started by the parent's test
        # run, does not survive a fork (every child hangs until its timeout): no pool at all
        env = dict(os.environ, OMP_NUM_THREADS="1", MKL_NUM_THREADS="1")
        subprocess.run([sys.executable, "-m", "mutmut", "run", *names, "--max-children", "1"],
                       check=False, env=env)
    print(table(results()))
    if args.survivors:
        for name in survivors():
            diff = subprocess.run(["mutmut", "show", name], capture_output=True, text=True)
            print(f"\n## {name}\n{diff.stdout}")


if __name__ == "__main__":
    main(sys.argv[1:])
