"""rl101.bench.dqn_ablation: its loop is rl101.dqn.dqn when every switch is on, and each
switch changes what it says (seconds: a few hundred CartPole steps)."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
import torch

from rl101 import dqn
from rl101.bench import dqn_ablation as ab

S = ab.SETTINGS
N_STEPS = 640  # learning starts at 500: 141 gradient steps


def _probe_q(net, probe):
    with torch.no_grad():
        return net(torch.as_tensor(probe)).numpy()


def test_full_dqn_is_rl101_dqn_step_for_step():
    """The ablation's DQN row is one call of rl101.dqn.dqn with the ablation's settings (the
    zoo-free recipe: no Double DQN, constant lr), not another loop."""
    probe = ab.start_states("CartPole-v1", n=8)
    mine = ab.train(gym.make("CartPole-v1"), n_steps=N_STEPS, rng=np.random.default_rng(5),
                    eval_every=N_STEPS, probe=probe, **S)
    ref = dqn.dqn(gym.make("CartPole-v1"), n_steps=N_STEPS, rng=np.random.default_rng(5),
                  gamma=S["gamma"], hidden=S["hidden"], lr=S["lr"],
                  batch_size=S["batch_size"], buffer_size=S["buffer_size"],
                  learning_starts=S["learning_starts"], train_freq=1, gradient_steps=1,
                  target_update=S["target_update"],
                  exploration_fraction=S["exploration_fraction"],
                  final_epsilon=S["final_epsilon"],
                  double=False, final_lr=None)  # the zoo's recipe, as the ablation's DQN
    # the same seed and settings: the same network
    np.testing.assert_allclose(mine["q_probe"][-1][1],
                               _probe_q(ref.q_net, probe).max(axis=1).mean(), rtol=1e-6)
    np.testing.assert_allclose(mine["returns"], ref.history["return"])


def test_switches_change_the_run():
    probe = ab.start_states("CartPole-v1", n=8)
    out = {name: ab.train(gym.make("CartPole-v1"), n_steps=N_STEPS,
                          rng=np.random.default_rng(5), eval_every=N_STEPS, probe=probe,
                          **S, **ab.VARIANTS[name])["q_probe"][-1][1]
           for name in ("DQN", "no target network", "Double DQN", "dueling")}
    # every variant trains a different network from the same seed (a switch that did nothing
    # would reproduce DQN's value exactly)
    assert len({round(v, 9) for v in out.values()}) == len(out), out


def test_dueling_heads_are_identifiable():
    net = ab.DuelingQNetwork(4, 3, 16, generator=torch.Generator().manual_seed(0))
    x = torch.randn(5, 4, generator=torch.Generator().manual_seed(1))
    with torch.no_grad():
        q = net(x)
        h = net.trunk(x)
        v, a = net.value(h), net.advantage(h)
    # Q = V + A - mean A, so the mean of Q over actions is V
    np.testing.assert_allclose(q.mean(-1, keepdim=True).numpy(), v.numpy(), rtol=1e-5,
                               atol=1e-6)
    np.testing.assert_allclose((q - q.mean(-1, keepdim=True)).numpy(),
                               (a - a.mean(-1, keepdim=True)).numpy(), rtol=1e-5, atol=1e-6)


def test_prioritized_without_replay_is_refused():
    with pytest.raises(ValueError, match="prioritized replay needs the replay memory"):
        ab.train(gym.make("CartPole-v1"), n_steps=10, rng=np.random.default_rng(0),
                 replay=False, prioritized=True)


def test_the_recipes_name_what_dqn_does_by_default():
    # "default" (no overrides) is the old defaults + batches of 128, written out as
    # double+lr-decay+batch-128, and the old defaults are the zoo's recipe + Double DQN + the
    # decaying rate: every argument the recipes set has that value as dqn()'s default
    import inspect

    from rl101.bench import dqn as bench

    defaults = {k: p.default for k, p in inspect.signature(dqn.dqn).parameters.items()
                if p.default is not inspect.Parameter.empty}
    assert bench.RECIPES["default"] == {}
    written_out = bench.RECIPES["double+lr-decay+batch-128"]
    assert {k: defaults[k] for k in written_out} == written_out
    assert bench.DOUBLE_LR_DECAY == dict(bench.ZOO_RL101, double=True, final_lr=0.0)
    assert {k: v for k, v in bench.DOUBLE_LR_DECAY.items() if defaults[k] != v} == {
        "batch_size": 64, "gradient_steps": 128}


def test_old_records_are_renamed_once_and_keep_their_old_name():
    from rl101.bench import dqn as bench

    old = {"learner": "rl101", "recipe": "default", "seed": 3, "final": 418.4}
    new = bench.rename_old(old)
    assert new["recipe"] == "double+lr-decay" and new["recipe_as_run"] == "default"
    assert old["recipe"] == "default"                      # the input is not changed
    assert bench.rename_old(new) == new                    # already renamed: unchanged
    cand = bench.rename_old({"learner": "rl101", "recipe": "default+batch-128", "seed": 0})
    assert cand["recipe"] == "default"                     # the new defaults' settings
    for same in ({"learner": "SB3", "seed": 0}, {"learner": "rl101", "recipe": "zoo"}):
        assert bench.rename_old(same) == same
    assert set(bench.RENAMED.values()) <= set(bench.RECIPES)
