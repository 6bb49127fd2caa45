"""Re-introduce the surviving mutants of the mutation report by hand, run the test meant to kill each, restore the file (python -m rl101.bench.mutation_verify, from the repository root)."""
# ruff: noqa: E501
import subprocess
import sys

M = [
 ("rl101/fa/control.py", "np.add.at(w[a], idx, alpha * (r + gamma * w[a2, idx2].sum() - q))", "np.add.at(w[a], idx, alpha / (r + gamma * w[a2, idx2].sum() - q))", "sarsa_matches", "sarsa_115"),
 ("rl101/fa/control.py", "idx2 = tiles.active(obs2)", "idx2 = tiles.active(None)", "sarsa_matches", "sarsa_106"),
 ("rl101/fa/control.py", "ret, n, terminated = 0.0, 0, False", "ret, n, terminated = 0.0, 1, False", "sarsa_matches", "sarsa_84"),
 ("rl101/alphazero/training.py", "visit_policy(N, 0.0), rng)", "visit_policy(N, 1.0), rng)", "most_visited", "self_play_60"),
 ("rl101/alphazero/training.py", "last_mover_first = (ply - 1) % 2 == 0", "last_mover_first = (ply - 1) % 2 != 0", "most_visited", "self_play_85"),
 ("rl101/alphazero/training.py", "outcomes[fin] = -v[done] if last_mover_first else v[done]", "outcomes[fin] = -v[done] if (last_mover_first) and False else v[done]", "most_visited", "self_play_88"),
 ("rl101/pg.py", "last = float(value_net(torch.from_numpy(encode(obs)))[0])", "last = float(value_net(torch.from_numpy(encode(None)))[0])", "bootstraps_the_baseline", "reinforce_254"),
 ("rl101/pg.py", "                b = v.detach()", "                b = None", "subtracts_the_baseline", "reinforce_271"),
 ("rl101/pg.py", '"episodes": len(history)', '"XXepisodesXX": len(history)', "bootstraps_the_baseline", "reinforce_152"),
 ("rl101/pg.py", 'lr = _checks.check_positive(lr, "lr", "reinforce")', 'lr = _checks.check_positive(lr, "lr", "XXreinforceXX")', "name_themselves", "reinforce_56"),
 ("rl101/ac/episodic.py", "gamma ** np.arange(T) if discount_actor", "gamma * np.arange(T) if discount_actor", "deck_update_actor", "deck_update_50"),
 ("rl101/ac/episodic.py", "loss_a = torch.stack(terms).sum() / len(batch)", "loss_a = torch.stack(terms).sum() * len(batch)", "deck_update_actor", "deck_update_65"),
 ("rl101/_units.py", 'gamma = _checks.check_gamma(gamma, "returns_to_go")', 'gamma = _checks.check_gamma(gamma, "XXreturns_to_goXX")', "name_themselves", "returns_to_go_7"),
]
for path, old, new, test, label in M:
    src = open(path).read()
    assert src.count(old) == 1, (label, src.count(old))
    open(path, "w").write(src.replace(old, new))
    try:
        r = subprocess.run([sys.executable, "-m", "pytest", "tests/test_learners.py", "-q", "-x",
                            "-p", "no:cacheprovider", "-k", test], capture_output=True, text=True)
    finally:
        open(path, "w").write(src)
    print(label, "KILLED" if r.returncode == 1 else f"SURVIVED rc={r.returncode}", flush=True)
