"""Re-introduce by hand the seven loop bugs of issue 18 and the surviving mutants of the mutation report, run the test meant to kill each, restore the file.

    python -m rl101.bench.mutation_verify [LABEL ...]     # from the repository root

Each entry: (file, line as it is, line with the bug, test file, pytest -k, label). KILLED means
the named test failed with the bug in; the file is restored after every run."""
# ruff: noqa: E501
import subprocess
import sys

T = "tests/test_learners.py"
D = "tests/test_deep_layer.py"
Q = "tests/test_dqn.py"
#: the seven one-line loop bugs that issue 18's review found no test could see
BUGS = [
 ("rl101/dqn.py", "value, delta = dqn_loss(q_net, target_net, batch, gamma, double=double,", "value, delta = dqn_loss(q_net, target_net, batch, gamma, double=False,", T, "double_dqn_estimates", "bug_dqn_double_ignored"),
 ("rl101/dqn.py", "weight=batch.weight if prioritized else None,", "weight=None,", T, "importance_weights_remove_the_bias", "bug_dqn_per_weights_dropped"),
 ("rl101/ac/episodic.py", "(0.5 * delta.pow(2) - scale * logp[0]).backward()", "(0.5 * delta.pow(2) + scale * logp[0]).backward()", T, "one_step_actor_critic_moves_toward", "bug_one_step_ac_actor_sign"),
 ("rl101/ac/onpolicy.py", "pg = -(adv_mb.detach() * logp).mean()", "pg = (adv_mb.detach() * logp).mean()", T, "on_policy_actors_move_toward and a2c", "bug_a2c_actor_sign"),
 ("rl101/ac/sac.py", "loss_a = (alpha_v * logp - torch.min(q1p, q2p)).mean()", "loss_a = (alpha_v * logp + torch.min(q1p, q2p)).mean()", T, "sac_actor_increases_q", "bug_sac_actor_minimises_q"),
 ("rl101/ac/episodic.py", "y = R + gamma * (1.0 - D) * critic(X2)[:, 0]", "y = R + gamma * critic(X2)[:, 0]", T, "critic_does_not_bootstrap_through_a_terminal_state and reinforce_with_critic", "bug_reinforce_with_critic_bootstraps_terminals"),
 ("rl101/alphazero/training.py", "pi = visit_policy(N, 1.0)", "pi = visit_policy(N, 0.0)", T, "self_play_records_tau_one", "bug_self_play_greedy_targets"),
]
M = BUGS + [
 ("rl101/fa/control.py", "np.add.at(w[a], idx, alpha * (r + gamma * w[a2, idx2].sum() - q))", "np.add.at(w[a], idx, alpha / (r + gamma * w[a2, idx2].sum() - q))", T, "sarsa_matches", "sarsa_115"),
 ("rl101/fa/control.py", "idx2 = tiles.active(obs2)", "idx2 = tiles.active(None)", T, "sarsa_matches", "sarsa_106"),
 ("rl101/fa/control.py", "ret, n, terminated = 0.0, 0, False", "ret, n, terminated = 0.0, 1, False", T, "sarsa_matches", "sarsa_84"),
 ("rl101/alphazero/training.py", "visit_policy(N, 0.0), rng)", "visit_policy(N, 1.0), rng)", T, "most_visited", "self_play_60"),
 ("rl101/alphazero/training.py", "last_mover_first = (ply - 1) % 2 == 0", "last_mover_first = (ply - 1) % 2 != 0", T, "final_board", "self_play_85"),
 ("rl101/alphazero/training.py", "outcomes[fin] = -v[done] if last_mover_first else v[done]", "outcomes[fin] = -v[done] if (last_mover_first) and False else v[done]", T, "final_board", "self_play_88"),
 ("rl101/pg.py", "last = float(value_net(torch.from_numpy(encode(obs)))[0])", "last = float(value_net(torch.from_numpy(encode(None)))[0])", T, "bootstraps_the_baseline", "reinforce_254"),
 ("rl101/pg.py", "                b = v.detach()", "                b = None", T, "subtracts_the_baseline", "reinforce_271"),
 ("rl101/pg.py", '"episodes": len(history)', '"XXepisodesXX": len(history)', T, "bootstraps_the_baseline", "reinforce_152"),
 ("rl101/pg.py", 'lr = _checks.check_positive(lr, "lr", "reinforce")', 'lr = _checks.check_positive(lr, "lr", "XXreinforceXX")', T, "name_themselves", "reinforce_56"),
 ("rl101/ac/episodic.py", "gamma ** np.arange(T) if discount_actor", "gamma * np.arange(T) if discount_actor", T, "deck_update_actor", "deck_update_50"),
 ("rl101/ac/episodic.py", "loss_a = torch.stack(terms).sum() / len(batch)", "loss_a = torch.stack(terms).sum() * len(batch)", T, "deck_update_actor", "deck_update_65"),
 ("rl101/_units.py", 'gamma = _checks.check_gamma(gamma, "returns_to_go")', 'gamma = _checks.check_gamma(gamma, "XXreturns_to_goXX")', T, "name_themselves", "returns_to_go_7"),
 ("rl101/ac/sac.py", "    callback_every: int = 1000,", "    callback_every: int = 1001,", T, "sac_records", "sac_11"),
 ("rl101/ac/sac.py", 'rng = _checks.check_rng(rng, "sac")', "rng = _checks.check_rng(rng, )", T, "sac_names", "sac_16"),
 ("rl101/ac/sac.py", '_check_env(env, "sac", discrete=False)', '_check_env(env, "XXsacXX", discrete=False)', T, "sac_names", "sac_25"),
 ("rl101/ac/sac.py", '_checks.check_positive(lr, "lr", "sac")', '_checks.check_positive(lr, "sac")', T, "sac_names", "sac_65"),
 ("rl101/ac/sac.py", 'target_entropy = _checks.check_number(target_entropy, "target_entropy", "sac")', 'target_entropy = _checks.check_number(target_entropy, "sac")', T, "sac_names", "sac_118"),
 ("rl101/ac/sac.py", "actor = SquashedGaussianActor(obs_dim, act_dim, low, high, hidden, generator=g)", "actor = SquashedGaussianActor(obs_dim, act_dim, low, high, hidden, )", T, "sac_records", "sac_165"),
 ("rl101/ac/sac.py", "opt_alpha = adam([log_alpha], lr)", "opt_alpha = None", T, "sac_learns_its_temperature", "sac_209"),
 ("rl101/ac/sac.py", "            ep_ret += float(r)", "            ep_ret = float(r)", T, "sac_records", "sac_331"),
 ("rl101/ac/sac.py", "        return snapshot(step + 1)", "        return snapshot(None)", T, "sac_records", "sac_487"),
 ("rl101/ac/onpolicy.py", 'N = _checks.check_positive_int(n_envs, "n_envs", who)', 'N = _checks.check_positive_int(n_envs, "XXn_envsXX", who)', T, "on_policy_names", "on_policy_27"),
 ("rl101/ac/onpolicy.py", '_checks.check_positive(lr, "lr", who)', "_checks.check_positive(lr, None, who)", T, "on_policy_names", "on_policy_57"),
 ("rl101/ac/onpolicy.py", 'n_epochs = _checks.check_positive_int(n_epochs, "n_epochs", who)', 'n_epochs = _checks.check_positive_int(n_epochs, "XXn_epochsXX", who)', T, "on_policy_names", "on_policy_71"),
 ("rl101/ac/onpolicy.py", 'info = {"steps": step, "updates": len(losses), "evaluations": evaluations,', 'info = {"STEPS": step, "updates": len(losses), "evaluations": evaluations,', T, "clip_fraction", "on_policy_177"),
 ("rl101/ac/onpolicy.py", '"seconds": time.perf_counter() - start, "clip_fraction": clip_fracs}', '"XXsecondsXX": time.perf_counter() - start, "clip_fraction": clip_fracs}', T, "clip_fraction", "on_policy_182"),
 ("rl101/ac/onpolicy.py", "for update in _progress(range(n_updates), progress, who):", "for update in _progress(range(n_updates), None, who):", T, "clip_fraction", "on_policy_212"),
 ("rl101/ac/onpolicy.py", "clip_fracs.append(float(((logp - OLD[idx]).exp() - 1).abs()", "clip_fracs.append(float(((logp - OLD[idx]).exp() - 2).abs()", T, "clip_fraction", "on_policy_429"),
 ("rl101/ac/onpolicy.py", "update == n_updates - 1):", "update == n_updates - 2):", T, "clip_fraction", "on_policy_460"),
 ("rl101/_deep.py", 'raise ValueError(f"target {tuple(target.shape)} must have the shape of value "', 'raise ValueError(f"target {tuple(None)} must have the shape of value "', D, "value_loss_clips", "value_loss_8"),
 ("rl101/_deep.py", '                         f"{tuple(value.shape)}")\n    err = (target - value)', '                         f"{tuple(None)}")\n    err = (target - value)', D, "value_loss_clips", "value_loss_9"),
 ("rl101/_deep.py", "v_clipped = old + torch.clamp(value - old, -float(clip), float(clip))", "v_clipped = old + torch.clamp(value - old, float(clip))", D, "value_loss_clips", "value_loss_26"),
 ("rl101/_deep.py", "return torch.max(err, (target - v_clipped).pow(2)).mean()", "return torch.max(None, (target - v_clipped).pow(2)).mean()", D, "value_loss_clips", "value_loss_32"),
 # dqn()'s loop: the survivors of the fourth session's sample (40 mutants of rl101.dqn.x_dqn)
 ("rl101/dqn.py", "    double: bool = True,", "    double: bool = False,", Q, "documented_recipe", "dqn_1"),
 ("rl101/dqn.py", "    threads: int | None = 1,", "    threads: int | None = 2,", Q, "thread_count_of_one", "dqn_20"),
 ("rl101/dqn.py", 'lr_s = as_schedule(lr, name="lr", low=0.0, high=float("inf"), low_open=True)', "lr_s = None", Q, "learning_rate_schedule_is_read", "dqn_106"),
 ("rl101/dqn.py", 'lr_s = as_schedule(lr, name="lr", low=0.0, high=float("inf"), low_open=True)', 'lr_s = as_schedule(lr, name="lr", low=0.0, low_open=True)', Q, "learning_rate_schedule_is_read", "dqn_115"),
 ("rl101/dqn.py", 'lr_s = as_schedule(lr, name="lr", low=0.0, high=float("inf"), low_open=True)', 'lr_s = as_schedule(lr, name="lr", low=0.0, high=float("XXinfXX"), low_open=True)', Q, "learning_rate_schedule_is_read", "dqn_121"),
 ("rl101/dqn.py", "if final_lr > lr:", "if final_lr >= lr:", Q, "learning_rate_schedule_is_read", "dqn_162"),
 ("rl101/dqn.py", 'low=0.0,\n                                                  high=float("inf"), low_open=True)', "low=0.0,\n                                                  low_open=True)", Q, "learning_rate_schedule_is_read", "dqn_192"),
 ("rl101/dqn.py", 'fraction = _checks.check_unit(exploration_fraction, "exploration_fraction", "dqn")', 'fraction = _checks.check_unit(exploration_fraction, None, "dqn")', Q, "errors_name_the_argument", "dqn_229"),
 ("rl101/dqn.py", 'eps_s = as_schedule(epsilon, name="epsilon", low=0.0, high=1.0)', "eps_s = as_schedule(epsilon, name=None, low=0.0, high=1.0)", Q, "errors_name_the_argument", "dqn_266"),
 ("rl101/dqn.py", '_checks.check_callable(callback, "callback", "dqn")', '_checks.check_callable(callback, "XXcallbackXX", "dqn")', Q, "errors_name_the_argument", "dqn_296"),
 ("rl101/dqn.py", '("batch_size", batch_size)', '("BATCH_SIZE", batch_size)', Q, "errors_name_the_argument", "dqn_66"),
 ("rl101/dqn.py", 'check_non_negative_int(learning_starts, "learning_starts", "dqn")', 'check_non_negative_int(learning_starts, "dqn")', Q, "errors_name_the_argument", "dqn_89"),
 ("rl101/dqn.py", "p.requires_grad_(False)", "p.requires_grad_(True)", Q, "frozen_target", "dqn_350"),
 ("rl101/dqn.py", '"seconds": time.perf_counter() - start, "kept": "final"}', '"seconds": time.perf_counter() + start, "kept": "final"}', Q, "frozen_target", "dqn_388"),
 ("rl101/dqn.py", "np.array(history, dtype=HISTORY_DTYPE), np.array(losses), encode,", "np.array(history, ), np.array(losses), encode,", Q, "frozen_target", "dqn_430"),
 ("rl101/dqn.py", "x = encode(obs)\n                ep_return, ep_length = 0.0, 0", "x = encode(obs)\n                ep_return, ep_length = 0.0, 1", Q, "frozen_target", "dqn_505"),
 ("rl101/dqn.py", "beta=beta_s(step)", "beta=beta_s(None)", Q, "reads_its_exponent", "dqn_528"),
 ("rl101/dqn.py", "or out != out:", "or out == out:", Q, "keep_best_returns_the_best", "dqn_611"),
]
only = set(sys.argv[1:])
for path, old, new, test_file, test, label in M:
    if only and label not in only:
        continue
    src = open(path).read()
    assert src.count(old) == 1, (label, src.count(old))
    open(path, "w").write(src.replace(old, new))
    try:
        r = subprocess.run([sys.executable, "-m", "pytest", test_file, "-q", "-x",
                            "-p", "no:cacheprovider", "-k", test], capture_output=True, text=True)
    finally:
        open(path, "w").write(src)
    tail = r.stdout.strip().splitlines()[-1] if r.stdout.strip() else ""
    print(label, "KILLED" if r.returncode == 1 else f"SURVIVED rc={r.returncode}", f"({tail})",
          flush=True)
