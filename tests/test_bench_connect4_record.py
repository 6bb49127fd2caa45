"""rl101.bench.connect4_record writes what the Connect-4 benchmark measured, as JSON (the
benchmark itself is replaced by a stub here: it takes CPU-minutes)."""

from __future__ import annotations

import json

import numpy as np

from rl101 import alphazero as az
from rl101.bench import connect4_record as rec


def test_record_keeps_the_benchmark_numbers(tmp_path, monkeypatch):
    history = np.zeros(3, dtype=az.HISTORY_DTYPE)
    history["games"] = [64, 128, 192]
    history["positions"] = [900, 1800, 2700]
    history["loss"] = [2.0, 1.5, 1.25]

    class Trained:
        pass

    Trained.history = history
    calls = []

    def fake_connect4(seed, cpu_minutes, n_positions):
        calls.append((seed, cpu_minutes, n_positions))
        return {"trained": Trained, "cpu": 61.0, "wall": 90.0,
                "policy_vs_minimax2": (40, 10, 50), "search_vs_minimax2": (70, 5, 25),
                "solver_policy": (0.55, 0.8), "solver_search": (0.65, 0.8)}

    monkeypatch.setattr(rec.bench, "connect4", fake_connect4)
    out = tmp_path / "c4.json"
    rec.main(["--out", str(out), "--seeds", "3", "--cpu-minutes", "0.5", "--positions", "7"])
    doc = json.loads(out.read_text())
    assert calls == [(3, 0.5, 7)]
    run = doc["runs"][0]
    assert (run["seed"], run["iterations"], run["games"], run["positions"]) == (3, 3, 192, 2700)
    assert run["policy_vs_minimax2"] == {"wins": 40, "draws": 10, "losses": 50}
    assert run["search_vs_minimax2"] == {"wins": 70, "draws": 5, "losses": 25}
    np.testing.assert_allclose([run["solver_policy"], run["solver_search"],
                                run["non_trivial_positions"]], [0.55, 0.65, 0.8])
    np.testing.assert_allclose(run["loss"], [2.0, 1.5, 1.25])
    assert doc["seeds"] == [3] and doc["command"].startswith("python -m rl101.bench.connect4")
    assert len(doc["commit"]) in (7, 40) or doc["commit"] == "unknown"
