"""Record a short SAC run on Pendulum-v1 as JSON, for chapter 10's page to draw.

    python -m rl101.bench.pendulum_record --out book/data/pendulum-sac.json [--seeds 0] \
        [--budget 4000] [--hidden 64] [--batch-size 64]

The protocol of ``python -m rl101.bench.sac`` (``rng`` from ``np.random.SeedSequence(seed)``,
10 greedy evaluation episodes on a Pendulum-v1 seeded ``10_000 + seed`` every
``--eval-every`` steps; :func:`rl101.bench._runs.run_seed`), with smaller networks, batches and
budget than that benchmark's 256 x 256 / 256 / 20,000, so that one seed costs about a CPU-minute.
The file holds the command, seeds, settings, commit, date, machine, load and each seed's
evaluations and CPU seconds.
"""

from __future__ import annotations

import argparse
import datetime
import json
import os
import platform
import sys

import torch

from rl101 import ac
from rl101.bench._runs import run_seed
from rl101.bench.dqn_ablation import _git_commit


def main(argv=None) -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--out", required=True)
    p.add_argument("--seeds", type=int, nargs="*", default=[0])
    p.add_argument("--budget", type=int, default=4000)
    p.add_argument("--eval-every", type=int, default=1000)
    p.add_argument("--hidden", type=int, default=64)
    p.add_argument("--batch-size", type=int, default=64)
    a = p.parse_args(argv)
    torch.set_num_threads(1)
    load0 = os.getloadavg()[0]
    runs = []
    for seed in a.seeds:
        r = run_seed(ac.sac, "Pendulum-v1", seed, a.budget, a.eval_every, -200.0,
                     hidden=a.hidden, batch_size=a.batch_size)
        runs.append({"seed": seed, "scores": r["scores"], "final": r["final"],
                     "cpu": round(r["cpu"], 1), "seconds": round(r["seconds"], 1)})
        print(json.dumps(runs[-1]), flush=True)
    doc = {"command": "python -m rl101.bench.pendulum_record " + " ".join(
               sys.argv[1:] if argv is None else argv),
           "env": "Pendulum-v1", "seeds": a.seeds, "budget": a.budget,
           "settings": {"hidden": a.hidden, "batch_size": a.batch_size,
                        "other": "rl101.ac.sac's defaults (the benchmark's)"},
           "commit": _git_commit(),
           "date": datetime.datetime.now(datetime.timezone.utc).isoformat(timespec="seconds"),
           "machine": f"{platform.machine()}, {os.cpu_count()} CPUs, torch "
                      f"{torch.__version__}, 1 thread",
           "load": [round(load0, 1), round(os.getloadavg()[0], 1)], "runs": runs}
    with open(a.out, "w") as f:
        json.dump(doc, f, indent=1)


if __name__ == "__main__":
    main()
