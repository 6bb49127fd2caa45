"""Behavioural tests of every deep learner's training loop (issue 18).

Each test runs a learner end to end on a tiny problem whose answer is known, with a budget of
seconds, and fails when a one-line bug in the loop changes that answer: the Double DQN switch,
prioritized replay's importance weights, the sign of the actor's step, SAC's actor climbing Q,
bootstrapping through a terminal state, AlphaZero's tau = 1 self-play targets, the
semi-gradient of a hashed tile coder. Every margin is stated where it is asserted: either a
bound on how often a correct loop fails, or why the seeded outcome is robust (the observed
spread over other seeds, and how far the buggy loop lands).
"""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
import torch
from numpy.testing import assert_allclose, assert_array_equal

from rl101 import ac, dqn, fa, pg
from rl101 import alphazero as az
from rl101.envs import games


# -------------------------------------------------------------------------------------------
# tiny environments with known answers
# -------------------------------------------------------------------------------------------
class Bandit(gym.Env):
    """One state, ``len(means)`` actions, each ending the episode with reward ``means[a]``
    (plus N(0, noise^2)). The terminal observation is the start observation (0): a critic
    that bootstraps through the terminal state learns :math:`V = r / (1 - \\gamma)`, not r."""

    def __init__(self, means=(1.0, 0.0), noise=0.0):
        self.means = np.asarray(means, dtype=float)
        self.noise = float(noise)
        self.observation_space = gym.spaces.Discrete(1)
        self.action_space = gym.spaces.Discrete(len(self.means))

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        return 0, {}

    def step(self, action):
        r = self.means[int(action)] + self.noise * float(self.np_random.normal())
        return 0, float(r), True, False, {}


class TwoState(gym.Env):
    """Two steps: in state 0 any action leads to state 1 (reward 0); in state 1 action
    ``good[1]`` ends with reward 1, the other with 0; in state 0, action ``good[0]`` is worth
    a reward 0.5 on the way. The best policy: ``good`` in both states."""

    def __init__(self, good=(1, 0)):
        self.good = good
        self.observation_space = gym.spaces.Discrete(2)
        self.action_space = gym.spaces.Discrete(2)

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        self.s = 0
        return 0, {}

    def step(self, action):
        if self.s == 0:
            self.s = 1
            return 1, 0.5 * float(int(action) == self.good[0]), False, False, {}
        return 1, float(int(action) == self.good[1]), True, False, {}


class MaxBias(gym.Env):
    """Sutton & Barto's example 6.7 with ``n`` actions everywhere: from state 0 every action
    leads to state 1 (reward 0), from state 1 every action ends the episode with reward
    N(0, 1). Every true action value is 0; :math:`\\max_a Q(1, a)` over noisy estimates is
    biased upward, and so is Q(0, .) learned from it."""

    def __init__(self, n=10):
        self.observation_space = gym.spaces.Discrete(2)
        self.action_space = gym.spaces.Discrete(n)

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        self.s = 0
        return 0, {}

    def step(self, action):
        if self.s == 0:
            self.s = 1
            return 1, 0.0, False, False, {}
        return 1, float(self.np_random.normal()), True, False, {}


class Skewed(gym.Env):
    """One state, one action, one-step episodes; the reward is 10 on every 10th episode and
    0 otherwise (deterministic): its mean is 1."""

    def __init__(self):
        self.observation_space = gym.spaces.Discrete(1)
        self.action_space = gym.spaces.Discrete(1)
        self.k = 0

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        return 0, {}

    def step(self, action):
        self.k += 1
        return 0, 10.0 if self.k % 10 == 0 else 0.0, True, False, {}


class Target(gym.Env):
    """A one-step continuous task: one observation, an action a in [-1, 1], reward
    -(a - 0.5)^2, then the episode ends. Q(x, a) = -(a - 0.5)^2: the best action is 0.5."""

    def __init__(self):
        self.observation_space = gym.spaces.Box(-1.0, 1.0, (1,), dtype=np.float32)
        self.action_space = gym.spaces.Box(-1.0, 1.0, (1,), dtype=np.float32)

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        return np.zeros(1, dtype=np.float32), {}

    def step(self, action):
        a = float(np.asarray(action).reshape(-1)[0])
        return np.zeros(1, dtype=np.float32), -(a - 0.5) ** 2, True, False, {}


def _rng(seed=0):
    return np.random.default_rng(seed)


# -------------------------------------------------------------------------------------------
# DQN: the Double DQN switch, importance weights, terminal targets
# -------------------------------------------------------------------------------------------
def _max_bias_estimate(double: bool, seed: int) -> float:
    """Mean of Q(0, .) over the actions, averaged over the second half of a run (true: 0).

    A small replay memory (60 transitions) that the target network lags by a whole memory
    makes the online network's and the target network's noise nearly independent, the
    condition under which Double DQN's evaluation removes the max's bias."""
    seen = []

    def record(step, trained):
        if step > 350:
            seen.append(trained.q(0).mean())

    dqn.dqn(MaxBias(), n_steps=700, rng=_rng(seed), double=double, gamma=1.0, hidden=32,
            lr=3e-2, batch_size=32, buffer_size=60, learning_starts=60, train_freq=2,
            gradient_steps=1, target_update=60, loss="mse", epsilon=1.0, callback=record,
            callback_every=20, final_lr=None)   # a constant lr (dqn's default decays it)
    return float(np.mean(seen))


def test_double_dqn_estimates_the_maximization_bias_lower():
    plain, double = _max_bias_estimate(False, 0), _max_bias_estimate(True, 0)
    # every true value is 0. Seed 0 gives plain 0.51, double 0.31; seeds 0-7 give plain
    # 0.44-0.76 and a gap of 0.02-0.39 (7 of 8 above 0.05). With `double` ignored the two
    # runs are the same run, draw for draw: the gap is exactly 0, whatever the seed
    # (so this seeded test cannot pass by luck with the bug)
    assert plain > 0.2, f"DQN's estimate {plain:.3f}: the maximization bias should show"
    assert plain - double > 0.05, (f"Double DQN's estimate {double:.3f} is not below DQN's "
                                   f"{plain:.3f}: is `double` passed to the targets?")


def _skewed_estimate(beta: float) -> float:
    seen = []

    def record(step, trained):
        if step > 300:
            seen.append(trained.q(0)[0])

    dqn.dqn(Skewed(), n_steps=600, rng=_rng(0), gamma=0.9, hidden=16, lr=1e-2,
            batch_size=64, learning_starts=100, train_freq=1, gradient_steps=1,
            target_update=10, loss="mse", epsilon=1.0, prioritized=True, priority_alpha=1.0,
            priority_beta=beta, callback=record, callback_every=20)
    return float(np.mean(seen))


def test_prioritized_replay_importance_weights_remove_the_bias():
    # rewards 0 (9 in 10) and 10 (1 in 10), one-step episodes: Q = E[r] = 1. Sampling with
    # P(i) ~ |delta_i| (alpha = 1) without correction has its fixed point where
    # sum |delta| delta = 0: 0.9 Q^2 = 0.1 (10 - Q)^2, Q = 2.5. With beta = 1 the weights
    # 1 / (N P(i)) make the expected gradient the uniform one: Q = 1.
    # Seeds 0-2 (800 steps) gave 2.47-2.51 and 0.99-1.03: the margins below are 10 times that
    uncorrected, corrected = _skewed_estimate(0.0), _skewed_estimate(1.0)
    assert_allclose(uncorrected, 2.5, atol=0.4,
                    err_msg="without importance weights the fixed point is Q = 2.5")
    assert_allclose(corrected, 1.0, atol=0.4,
                    err_msg="with beta = 1 prioritized replay must estimate E[r] = 1: are "
                            "the importance weights applied to the loss?")


# -------------------------------------------------------------------------------------------
# the actors must move toward the better action
# -------------------------------------------------------------------------------------------
def _p_best(trained, obs=0, best=0):
    return float(trained.probs(obs)[best])


def test_reinforce_moves_toward_the_better_arm():
    # reward 1 for arm 0, 0 for arm 1: each update raises log pi(a) in proportion to the
    # return, so p(arm 0) goes from 0.5 to above 0.9 in 150 episodes (0.97-0.99 over
    # seeds 0-4); with the gradient's sign flipped it falls toward 0
    for baseline in (False, True):
        t = pg.reinforce(Bandit(), n_episodes=150, rng=_rng(0), baseline=baseline, hidden=16,
                         lr=1e-2)
        assert _p_best(t) > 0.9, f"baseline={baseline}: p(best) = {_p_best(t):.3f}"


def test_one_step_actor_critic_moves_toward_the_better_arm():
    t = ac.one_step_actor_critic(Bandit(), n_episodes=150, rng=_rng(0), hidden=16,
                                 lr_actor=1e-2, lr_critic=1e-2)
    assert _p_best(t) > 0.9, f"p(best) = {_p_best(t):.3f}: is the actor's step a descent?"


def test_reinforce_with_critic_moves_toward_the_better_arm():
    t = ac.reinforce_with_critic(Bandit(), n_episodes=200, rng=_rng(0), hidden=16,
                                 episodes_per_update=4, critic_epochs=5)
    assert _p_best(t) > 0.9, f"p(best) = {_p_best(t):.3f}"


@pytest.mark.parametrize("algo", ["a2c", "ppo"])
def test_on_policy_actors_move_toward_the_better_arm(algo):
    learner = getattr(ac, algo)
    kw = dict(n_envs=4, rollout=8, hidden=16, lr=1e-2)
    if algo == "ppo":
        kw.update(n_epochs=2, batch_size=None, anneal_lr=False, anneal_clip=False)
    t = learner(Bandit(), n_steps=1600, rng=_rng(0), **kw)
    assert _p_best(t) > 0.9, f"{algo}: p(best) = {_p_best(t):.3f}"


@pytest.mark.parametrize("learner", ["reinforce", "one_step_actor_critic",
                                     "reinforce_with_critic", "a2c", "ppo"])
def test_actors_learn_a_two_state_mdp(learner):
    # the best policy takes action 1 in state 0 and action 0 in state 1 (the index of the
    # better action differs between the states, so a policy that ignores the state fails)
    env = TwoState(good=(1, 0))
    if learner == "reinforce":
        t = pg.reinforce(env, n_episodes=300, rng=_rng(1), hidden=16, lr=1e-2)
    elif learner in ("one_step_actor_critic", "reinforce_with_critic"):
        kw = dict(critic_epochs=5) if learner == "reinforce_with_critic" else {}
        t = getattr(ac, learner)(env, n_episodes=200, rng=_rng(1), hidden=16,
                                 lr_actor=1e-2, lr_critic=1e-2, **kw)
    else:
        kw = dict(n_epochs=2, batch_size=None) if learner == "ppo" else {}
        t = getattr(ac, learner)(env, n_steps=2400, rng=_rng(1), n_envs=4, rollout=8,
                                 hidden=16, lr=1e-2, **kw)
    assert t.probs(0)[1] > 0.8 and t.probs(1)[0] > 0.8, (t.probs(0), t.probs(1))


# -------------------------------------------------------------------------------------------
# critics: a terminal transition does not bootstrap
# -------------------------------------------------------------------------------------------
@pytest.mark.parametrize("learner", ["one_step_actor_critic", "reinforce_with_critic", "a2c",
                                     "ppo"])
def test_critic_does_not_bootstrap_through_a_terminal_state(learner):
    # both arms pay 1 and end the episode; the terminal observation is the start one, so a
    # critic that bootstraps through it converges to 1 / (1 - 0.5) = 2 instead of V = 1
    env = Bandit(means=(1.0, 1.0))
    if learner in ("one_step_actor_critic", "reinforce_with_critic"):
        kw = dict(critic_epochs=5) if learner == "reinforce_with_critic" else {}
        t = getattr(ac, learner)(env, n_episodes=200, rng=_rng(0), gamma=0.5, hidden=16,
                                 lr_actor=1e-2, lr_critic=1e-2, **kw)
    else:
        kw = dict(n_epochs=2, batch_size=None) if learner == "ppo" else {}
        t = getattr(ac, learner)(env, n_steps=1600, rng=_rng(0), gamma=0.5, n_envs=4,
                                 rollout=8, hidden=16, lr=1e-2, **kw)
    assert_allclose(t.value(0), 1.0, atol=0.2,
                    err_msg=f"{learner}: V = 1 (reward 1, then terminal); 2 would mean the "
                            "critic bootstraps through the terminal state")


def test_dqn_does_not_bootstrap_through_a_terminal_state():
    t = dqn.dqn(Bandit(means=(1.0, 1.0)), n_steps=600, rng=_rng(0), gamma=0.5, hidden=16,
                lr=1e-2, batch_size=32, learning_starts=50, train_freq=1, gradient_steps=1,
                target_update=10, loss="mse", epsilon=1.0)
    assert_allclose(t.q(0), [1.0, 1.0], atol=0.15)


# -------------------------------------------------------------------------------------------
# SAC: the actor climbs Q
# -------------------------------------------------------------------------------------------
def test_sac_actor_increases_q():
    # reward -(a - 0.5)^2 in one step: Q(x, a) is that reward, and the actor minimising
    # alpha log pi - Q moves its mean to 0.5 (0.45-0.55 over seeds 0-4 at alpha = 0.01). An
    # actor minimising Q instead goes to the far end, a = -1 (Q = -2.25).
    t = ac.sac(Target(), n_steps=500, rng=_rng(0), hidden=32, batch_size=64,
               learning_starts=100, alpha=0.01, lr=3e-3)
    a = float(t.act(np.zeros(1, dtype=np.float32))[0])
    assert_allclose(a, 0.5, atol=0.15, err_msg="SAC's greedy action should maximise Q")
    x = torch.zeros(1, 2)
    with torch.no_grad():
        q = [float(c(x)[0, 0]) for c in t.critic]
    assert_allclose(q, [-0.25, -0.25], atol=0.15)   # Q(x, 0) = -(0 - 0.5)^2


class _Steps(gym.Env):
    """A continuous task with reward 1 per step, cut by a time limit after 5 steps."""

    observation_space = gym.spaces.Box(-1.0, 1.0, (1,), dtype=np.float32)
    action_space = gym.spaces.Box(-1.0, 1.0, (1,), dtype=np.float32)

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        self.t = 0
        return np.zeros(1, dtype=np.float32), {}

    def step(self, action):
        self.t += 1
        return np.zeros(1, dtype=np.float32), 1.0, False, self.t == 5, {}


def test_sac_records_returns_steps_and_calls_back_every_1000_steps():
    """Before learning starts SAC acts at random and takes no gradient step (cheap): the
    history adds each step's reward (return 5 per episode), the callback comes at its
    default cadence, every 1,000 steps, and after the last step, and info counts the
    steps; the actor's weights come from rng alone and torch's global generator is left
    alone (two runs from one seed give the same actor)."""
    seen = []
    state = torch.get_rng_state()
    t = ac.sac(_Steps(), n_steps=1005, rng=_rng(0), hidden=8, learning_starts=10**6,
               callback=lambda step, trained: seen.append(step))
    assert torch.equal(torch.get_rng_state(), state)
    assert seen == [1000, 1005] and [s for s, _ in t.info["evaluations"]] == seen
    assert t.info["steps"] == 1005 and t.info["updates"] == 0
    assert_array_equal(t.history["return"], 5.0)
    assert_array_equal(t.history["length"], 5)
    assert_array_equal(t.history["step"], 5 * np.arange(1, 202))
    again = ac.sac(_Steps(), n_steps=5, rng=_rng(0), hidden=8, learning_starts=10**6)
    for p, q in zip(t.actor.parameters(), again.actor.parameters(), strict=True):
        assert torch.equal(p, q)


def test_sac_learns_its_temperature():
    """alpha=None learns the temperature with its own optimiser: it moves from 1."""
    t = ac.sac(Target(), n_steps=40, rng=_rng(0), hidden=8, batch_size=8, learning_starts=10)
    alphas = t.info["alpha"]
    assert alphas[0] == 1.0 and len(alphas) == 31 and alphas[-1] != 1.0


def test_sac_names_itself_and_the_argument_in_its_errors():
    env, rng = Target(), _rng(0)
    with pytest.raises(TypeError, match=r"^sac: rng"):
        ac.sac(env, n_steps=5, rng=0)
    with pytest.raises(TypeError, match=r"^sac needs a Box"):
        ac.sac(gym.make("CartPole-v1"), n_steps=5, rng=rng)
    with pytest.raises(ValueError, match=r"^sac: lr must be positive"):
        ac.sac(env, n_steps=5, rng=rng, lr=0.0)
    with pytest.raises(TypeError, match=r"^sac: target_entropy must be a number"):
        ac.sac(env, n_steps=5, rng=rng, target_entropy="high")


@pytest.mark.parametrize("algo", ["a2c", "ppo"])
def test_on_policy_names_itself_and_the_argument_in_its_errors(algo):
    learner, rng = getattr(ac, algo), _rng(0)
    cases = [({"n_envs": 0}, "n_envs"), ({"lr": 0.0}, "lr")]
    if algo == "ppo":                        # a2c takes one pass: it has no n_epochs
        cases.append(({"n_epochs": 0}, "n_epochs"))
    for kw, arg in cases:
        with pytest.raises(ValueError, match=rf"^{algo}: {arg} must be"):
            learner(Bandit(), n_steps=8, rng=rng, **kw)


def test_ppo_info_clip_fraction_and_callback_at_the_end(capsys):
    """One rollout of 4 x 8 steps, 2 epochs of 2 minibatches: info says the steps; the
    clip fraction of the first minibatch is 0 (the policy has not moved yet: every ratio
    is 1) and each one is the share of |ratio - 1| > clip, in [0, 1]; a callback whose
    cadence is longer than the run is called once, after the last update; progress=True
    draws a bar named after the learner."""
    seen = []
    t = ac.ppo(Bandit(), n_steps=64, rng=_rng(0), n_envs=4, rollout=8, hidden=8, lr=0.5,
               n_epochs=2, batch_size=16, callback=lambda step, trained: seen.append(step),
               callback_every=10_000, progress=True)
    assert t.info["steps"] == 64 and t.info["updates"] == 8 and t.info["seconds"] > 0
    fractions = t.info["clip_fraction"]
    assert len(fractions) == 8 and fractions[0] == 0.0
    assert all(0.0 <= f <= 1.0 for f in fractions) and max(fractions) > 0.0  # lr 0.5 moves
    assert seen == [64]
    assert "ppo" in capsys.readouterr().err


def test_sac_rejects_a_negative_temperature():
    with pytest.raises(ValueError, match="alpha"):
        ac.sac(Target(), n_steps=10, rng=_rng(0), alpha=-0.1)


# -------------------------------------------------------------------------------------------
# AlphaZero: self-play records the tau = 1 visit distribution
# -------------------------------------------------------------------------------------------
def _entropy(p):
    p = np.asarray(p, dtype=float)
    return -np.sum(np.where(p > 0, p * np.log(np.where(p > 0, p, 1.0)), 0.0), axis=-1)


def test_self_play_records_tau_one_visit_distributions():
    game = games.TicTacToe()
    evaluate = az.uniform_evaluator(game)
    data = az.self_play(game, evaluate, n_games=3, n_simulations=30, rng=_rng(0),
                        dirichlet_alpha=None, temperature_moves=9)
    # without root noise the search is a function of the state: search each recorded state
    # again and compare with the tau = 1 distribution N / sum N
    for s, pi in zip(data.states[:12], data.pi[:12], strict=True):
        N, _ = az.mcts_search(game, (int(s[0]), int(s[1])), n_simulations=30,
                              evaluate=evaluate)
        assert_allclose(pi, N / N.sum(), atol=1e-12)
        assert_allclose(_entropy(pi), _entropy(N / N.sum()), atol=1e-12)
    # 30 simulations over 9 uniform moves at the root: high entropy, far from a greedy target
    assert _entropy(data.pi[0]) > 1.5


def test_train_fits_the_self_play_targets():
    # one iteration, many steps on its positions: the network's policy at the empty board
    # goes to the mean of its (augmented) tau = 1 targets there
    game = games.TicTacToe()
    t = az.train(game, rng=_rng(0), n_iterations=1, games_per_iteration=16, n_simulations=16,
                 hidden=32, lr=1e-2, c=0.0, steps_per_iteration=300, batch_size=64)
    p = t.policy(game.initial())
    # the empty board's targets are symmetrised by augmentation: corners alike, edges alike
    corners, edges = p[[0, 2, 6, 8]], p[[1, 3, 5, 7]]
    assert_allclose(corners, corners.mean(), atol=0.03)
    assert_allclose(edges, edges.mean(), atol=0.03)
    assert _entropy(p) > 1.5
    assert t.history["games"][-1] == 16 and t.history["positions"][-1] > 16 * 5


def test_train_rejects_zero_games():
    with pytest.raises(ValueError, match="games_per_iteration"):
        az.train("tictactoe", rng=_rng(0), n_iterations=1, games_per_iteration=0)


# -------------------------------------------------------------------------------------------
# fa: control and batch methods
# -------------------------------------------------------------------------------------------
class Line(gym.Env):
    """A one-step task on [0, 1]: action 0 pays 1 left of 0.5, action 1 pays 1 right of it."""

    def __init__(self):
        self.observation_space = gym.spaces.Box(0.0, 1.0, (1,), dtype=np.float64)
        self.action_space = gym.spaces.Discrete(2)

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        self.x = float(self.np_random.random())
        return np.array([self.x]), {}

    def step(self, action):
        good = int(self.x >= 0.5)
        return np.array([self.x]), float(int(action) == good), True, False, {}


def test_semi_gradient_sarsa_learns_the_one_step_values():
    tiles = fa.TileCoder([0.0], [1.0], 4, 4)
    out = fa.semi_gradient_sarsa(Line(), tiles, n_episodes=2000, alpha=0.1 / 4, rng=_rng(0),
                                 epsilon=1.0)
    xs = np.array([0.1, 0.3, 0.7, 0.9])
    q = np.stack([out.w[:, tiles.active(x)].sum(axis=1) for x in xs])
    assert_allclose(q, [[1, 0], [1, 0], [0, 1], [0, 1]], atol=0.15)


def test_hashed_tile_coding_applies_a_repeated_index_twice():
    # hash_size = 1: every tiling's tile is feature 0, so x(s) = (n_tilings,) and
    # q = n_tilings w; the semi-gradient step is w += alpha (r - q) x = alpha n_tilings r
    tiles = fa.TileCoder([0.0], [1.0], 4, 4, hash_size=1)
    assert_array_equal(tiles(np.array([0.3])), [4.0])
    out = fa.semi_gradient_sarsa(Bandit(means=(1.0, 1.0)), tiles, n_episodes=1, alpha=0.1,
                                 rng=_rng(0), epsilon=0.0)
    assert_allclose(out.w.sum(), 0.1 * 4 * 1.0)
    # two steps of reward 1 (one action, gamma = 1): the bootstrapped step, then the
    # terminal one: w1 = alpha n r (delta = r + q - q = r), w2 = w1 + alpha n (r - n w1)
    out = fa.semi_gradient_sarsa(TwoSteps(), tiles, n_episodes=1, alpha=0.1, rng=_rng(0))
    w1 = 0.1 * 4 * 1.0
    assert_allclose(out.w, [[w1 + 0.1 * 4 * (1.0 - 4 * w1)]])


class TwoSteps(gym.Env):
    """One observation (0.5), one action, reward 1 per step, terminated after two steps."""

    observation_space = gym.spaces.Box(0.0, 1.0, (1,), dtype=np.float64)
    action_space = gym.spaces.Discrete(1)

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        self.t = 0
        return np.array([0.5]), {}

    def step(self, action):
        self.t += 1
        return np.array([0.5]), 1.0, self.t == 2, False, {}


def test_approximate_q_iteration_stops_at_terminal_transitions():
    # one state, one action: reward 1 then terminal (the next state is the same state):
    # Q = 1, not 1 / (1 - gamma)
    batch = fa.Transitions(s=np.array([0]), a=np.array([0]), r=np.array([1.0]),
                           s2=np.array([0]), terminated=np.array([True]),
                           end=np.array([True]))
    out = fa.approximate_q_iteration(batch, np.eye(1), n_actions=1, gamma=0.9, n_iter=20)
    assert_allclose(out.theta, [[1.0]])
    fq = fa.fitted_q_iteration(batch, n_actions=1, gamma=0.9, n_iter=5, rng=_rng(0),
                               n_estimators=3)
    assert_allclose(fq.predict(np.array([0.0])), [[1.0]])


# -------------------------------------------------------------------------------------------
# defects of the same review, one test each
# -------------------------------------------------------------------------------------------
def test_one_hot_wrapper_honours_the_space_start():
    class Shifted(Bandit):
        def __init__(self):
            super().__init__()
            self.observation_space = gym.spaces.Discrete(3, start=5)

        def reset(self, *, seed=None, options=None):
            return 6, {}

    env = dqn.OneHot(Shifted())
    obs, _ = env.reset()
    assert_array_equal(obs, [0.0, 1.0, 0.0])       # state 6 of {5, 6, 7} is slot 1
    encode, n = dqn.observation_encoder(gym.spaces.Discrete(3, start=5))
    assert n == 3
    assert_array_equal(encode(7), [0.0, 0.0, 1.0])


def test_dqn_final_epsilon_one_is_a_constant_schedule():
    # final_epsilon = 1 used to divide by 1 - final_epsilon = 0
    t = dqn.dqn(Bandit(), n_steps=40, rng=_rng(0), final_epsilon=1.0, learning_starts=20,
                train_freq=10, gradient_steps=1, hidden=8, batch_size=8)
    assert len(t.history) == 40 and len(t.losses) == 3    # updates at steps 20, 30, 40
    with pytest.raises(ValueError, match="final_epsilon"):
        dqn.dqn(Bandit(), n_steps=10, rng=_rng(0), final_epsilon=1.5)


def test_one_step_actor_critic_rejects_max_steps_zero():
    # max_steps = 0 used to raise UnboundLocalError at the end of the first episode
    with pytest.raises(ValueError, match="max_steps"):
        ac.one_step_actor_critic(Bandit(), n_episodes=1, rng=_rng(0), max_steps=0)
    t = ac.one_step_actor_critic(TwoState(), n_episodes=3, rng=_rng(0), max_steps=1)
    assert_array_equal(t.history["length"], [1, 1, 1])    # cut after one step each


def test_mcts_player_never_plays_an_occupied_cell():
    game = games.TicTacToe()
    s = game.initial()
    for a in (0, 4):                     # cells 0 and 4 taken; the prior loves them
        s = game.play(s, a)

    def greedy_prior(states):
        p = np.zeros((len(states), 9))
        p[:, [0, 4]] = 1.0
        return p, np.zeros(len(states))

    for n_sims in (0, 1, 5):
        move = az.mcts_player(greedy_prior, n_sims)(game, s, _rng(0))
        assert move in game.legal_moves(s), (n_sims, move)


def test_one_error_rule_across_the_deep_modules():
    # a wrong type is a TypeError, a wrong value a ValueError (tests/test_conventions.py
    # checks every module's cases; these are the ones the review found differing)
    for call in (lambda: dqn.dqn("CartPole", n_steps=1, rng=_rng()),
                 lambda: pg.reinforce("CartPole", n_episodes=1, rng=_rng()),
                 lambda: ac.ppo("CartPole", n_steps=1, rng=_rng()),
                 lambda: ac.sac(Bandit(), n_steps=1, rng=_rng()),
                 lambda: dqn.dqn(Target(), n_steps=1, rng=_rng()),
                 lambda: dqn.dqn(Bandit(), n_steps=1, rng=_rng(), callback=3),
                 lambda: ac.a2c(Bandit(), n_steps=1, rng=_rng(), callback=3)):
        with pytest.raises(TypeError):
            call()
    for call in (lambda: dqn.dqn(Bandit(), n_steps=1, rng=_rng(), learning_starts=-1),
                 lambda: az.train("tictactoe", rng=_rng(), games_per_iteration=0),
                 lambda: ac.sac(Target(), n_steps=1, rng=_rng(), alpha=-1.0)):
        with pytest.raises(ValueError):
            call()


# -- tests added from the mutation report (rl101.bench.mutation): each kills a surviving mutant
class _Line(gym.Env):
    """A deterministic line: x = 0, 1/4, 1/2, ... (a Box observation); every step earns -1
    (action 0) or -2 (action 1); the episode terminates after ``n`` steps."""

    observation_space = gym.spaces.Box(0.0, 1.0, (1,), dtype=np.float64)
    action_space = gym.spaces.Discrete(2)

    def __init__(self, n=3):
        self.n = n

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        self.t = 0
        return np.array([0.0]), {}

    def step(self, a):
        self.t += 1
        return np.array([self.t / 4]), -1.0 - int(a), self.t >= self.n, False, {}


def test_semi_gradient_sarsa_matches_the_update_written_out():
    """Greedy (epsilon = 0) from weights without ties: the actions, hence the whole episode,
    are determined; the weights must be those of the update written with explicit loops
    (w[a, i] += alpha * delta for each active tile, repeated tiles counted each time), and
    the recorded length the number of steps."""
    tiles = fa.TileCoder([0.0], [1.0], 4, 3)
    w0 = np.random.default_rng(5).normal(size=(2, tiles.n_features))
    alpha, gamma = 0.1, 0.9
    res = fa.semi_gradient_sarsa(_Line(3), tiles, n_episodes=2, alpha=alpha, gamma=gamma,
                                 epsilon=0.0, rng=np.random.default_rng(0), w0=w0)
    w = w0.copy()
    lengths = []
    for _ in range(2):
        env = _Line(3)
        obs, _ = env.reset()
        idx = tiles.active(obs)
        a = int(np.argmax(w[:, idx].sum(axis=1)))
        n = 0
        while True:
            obs2, r, term, _, _ = env.step(a)
            n += 1
            q = w[a, idx].sum()
            if term:
                delta = r - q
            else:
                idx2 = tiles.active(obs2)
                a2 = int(np.argmax(w[:, idx2].sum(axis=1)))
                delta = r + gamma * w[a2, idx2].sum() - q
            for i in idx:
                w[a, i] += alpha * delta
            if term:
                break
            idx, a = idx2, a2
        lengths.append(n)
    assert_allclose(res.w, w, atol=1e-12)
    assert_array_equal(res.history["length"], lengths)


def test_self_play_plays_the_most_visited_move_after_the_temperature_moves():
    """After ``temperature_moves`` plies the move is the most visited one (tau -> 0; ties at
    random), while the recorded targets stay the tau = 1 visit distributions. With
    temperature_moves = 0 and a uniform evaluator, every move of 20 games is checked; a
    self-play that kept sampling from tau = 1 plays a less visited move in one of these
    ~95 positions with probability close to 1 (the visit counts of 12 simulations are
    spread over several moves at the first plies)."""
    game = games.TicTacToe()
    data = az.self_play(game, az.uniform_evaluator(game), n_games=20, n_simulations=12,
                        rng=np.random.default_rng(0), temperature_moves=0,
                        dirichlet_alpha=None)
    start = np.concatenate([[0], np.cumsum(data.lengths)])
    checked = 0
    for g in range(len(data.lengths)):
        for k in range(start[g], start[g + 1] - 1):
            state, nxt = tuple(data.states[k]), tuple(data.states[k + 1])
            played = [a for a in game.legal_moves(state) if game.play(state, a) == nxt]
            assert len(played) == 1
            pi = data.pi[k]
            assert pi[played[0]] == pi.max(), (g, k, pi)
            checked += 1
    assert checked > 80
    # z is the outcome for the player to move: the first position of a game is the first
    # player's, so its z is the game's outcome; then the sign alternates per ply
    for g in range(len(data.lengths)):
        z = data.z[start[g]:start[g + 1]]
        assert z[0] == data.outcomes[g]
        assert_array_equal(z[1:], -z[:-1])
    assert set(np.unique(data.outcomes)) <= {-1.0, 0.0, 1.0}


def test_self_play_z_is_the_final_board_from_the_movers_view():
    """Each recorded z against the final board of its game: the game ends one move after its
    last recorded position; that move either fills the board (the only legal move left, so
    the final board is known) or wins for its mover (a tic-tac-toe game can end early no other
    way). The winner seen from each recorded position's mover gives z, and from the first
    player's, ``outcomes``. A self-play that scored the games for the wrong player (outcomes
    and z flipped together, which the alternation test cannot see) fails here."""
    game = games.TicTacToe()
    data = az.self_play(game, az.uniform_evaluator(game), n_games=24, n_simulations=8,
                        rng=np.random.default_rng(3), temperature_moves=9,
                        dirichlet_alpha=None)
    start = np.concatenate([[0], np.cumsum(data.lengths)])
    for g, L in enumerate(data.lengths):
        last = tuple(int(v) for v in data.states[start[g] + L - 1])
        # the moves that end the game from the last recorded position, and their result for
        # the one who plays them (terminal_value is for the player to move after it)
        ends = {-game.terminal_value(game.play(last, a)) for a in game.legal_moves(last)
                if game.terminal_value(game.play(last, a)) is not None}
        assert len(ends) == 1, (g, ends)             # every ending move gives the same result
        last_mover = ends.pop()                      # +1: the last mover won; 0: a draw
        plies_to_last = L - 1 - np.arange(L)         # the mover at ply k is the last mover's
        expected = last_mover * (-1.0) ** plies_to_last   # ... opponent when this is odd
        assert_array_equal(data.z[start[g]:start[g + 1]], expected, err_msg=f"game {g}")
        assert data.outcomes[g] == expected[0]
    # both players win some of these games, so a flipped sign cannot pass by symmetry
    assert {-1.0, 1.0} <= set(data.outcomes.tolist())


class _Constant(gym.Env):
    """One observation, reward 1 per step, never terminates (a time limit cuts it)."""

    observation_space = gym.spaces.Box(1.0, 1.0, (1,), dtype=np.float32)
    action_space = gym.spaces.Discrete(2)

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        return np.ones(1, dtype=np.float32), {}

    def step(self, a):
        return np.ones(1, dtype=np.float32), 1.0, False, False, {}


def test_reinforce_bootstraps_the_baseline_after_a_time_limit():
    """Episodes of 3 steps cut by a time limit, reward 1, gamma = 0.5, one observation: with
    the returns-to-go completed by v(x_T), the baseline's fixed point is
    V = 1 / (1 - gamma) = 2; without (bootstrap_truncated=False) it is the mean of the
    returns-to-go (1.75 + 1.5 + 1) / 3 = 1.417. 400 episodes, seeded."""
    def run(bootstrap):
        env = gym.wrappers.TimeLimit(_Constant(), max_episode_steps=3)
        t = pg.reinforce(env, n_episodes=400, rng=np.random.default_rng(0), gamma=0.5,
                         hidden=8, lr=1e-3, lr_value=3e-2, bootstrap_truncated=bootstrap)
        return t.value(np.ones(1, dtype=np.float32))

    assert run(True) == pytest.approx(2.0, abs=0.15)
    assert run(False) == pytest.approx(17 / 12, abs=0.15)
    t = pg.reinforce(gym.wrappers.TimeLimit(_Constant(), max_episode_steps=3), n_episodes=3,
                     rng=np.random.default_rng(0), hidden=8)
    assert {"steps", "episodes", "seconds", "evaluations"} <= set(t.info)
    assert t.info["episodes"] == 3 and t.info["steps"] == 9 and len(t.losses) == 3


def test_reinforce_subtracts_the_baseline_in_the_policy_step():
    """Every action earns the same reward (1 per step, 2 steps, gamma = 1): once the baseline
    has learned V = G, the policy loss -(G - V) log pi is ~0, while without a baseline it
    stays -G_t log pi, averaged over the steps ~ 1.5 log 2 = 1.04 for a near-uniform policy.
    The recorded losses of the last 100 of 300 episodes (measured: < 0.3 with, 1.04
    without)."""
    def last_losses(baseline):
        env = gym.wrappers.TimeLimit(_Constant(), max_episode_steps=2)
        t = pg.reinforce(env, n_episodes=300, rng=np.random.default_rng(1), gamma=1.0,
                         hidden=8, lr=1e-3, lr_value=5e-2, baseline=baseline,
                         bootstrap_truncated=False)
        return float(np.abs(t.losses[-100:]).mean())

    assert last_losses(True) < 0.3
    assert last_losses(False) > 0.7


@pytest.mark.parametrize("discount_actor", [True, False])
def test_deck_update_actor_step_is_the_discounted_reinforce_step(discount_actor):
    """reinforce_with_critic's actor step on K = 2 episodes, written out: the loss
    -(1/K) sum_k sum_t gamma^t (G_{k,t} - V(x_{k,t})) log pi(a_{k,t} | x_{k,t}) (gamma^t only
    with discount_actor), one SGD step; the critic is left alone (critic_epochs = 0)."""
    from rl101 import _deep
    from rl101.ac.episodic import _deck_update

    g = _deep.torch_generator(np.random.default_rng(0))
    actor, critic = _deep.MLP(3, 2, 8, generator=g), _deep.MLP(3, 1, 8, generator=g)
    rng = np.random.default_rng(1)
    batch = []
    for T in (3, 2):
        xs = rng.normal(size=(T, 3)).astype(np.float32)
        batch.append((xs, rng.integers(2, size=T), rng.normal(size=T),
                      rng.normal(size=(T, 3)).astype(np.float32), np.zeros(T)))
    gamma = 0.8
    ref = [p.detach().clone().requires_grad_(True) for p in actor.parameters()]
    before_critic = [p.detach().clone() for p in critic.parameters()]
    loss = 0.0
    for xs, acts, rews, _, _ in batch:
        T = len(rews)
        G = torch.tensor([sum(gamma**(j - t) * rews[j] for j in range(t, T)) for t in range(T)])
        x = torch.from_numpy(xs)
        with torch.no_grad():
            adv = G.float() - critic(x)[:, 0]
        logits = torch.func.functional_call(actor, dict(zip(
            [n for n, _ in actor.named_parameters()], ref, strict=True)), (x,))
        logp = torch.log_softmax(logits, -1)[torch.arange(T), torch.from_numpy(acts)]
        disc = gamma ** torch.arange(T, dtype=torch.float32) if discount_actor else 1.0
        loss = loss - (disc * adv * logp).sum()
    (loss / len(batch)).backward()
    opt_a = torch.optim.SGD(actor.parameters(), lr=0.1)
    opt_c = torch.optim.SGD(critic.parameters(), lr=0.1)
    out = _deck_update(batch, actor, critic, opt_a, opt_c, gamma, 0, discount_actor)
    assert out == pytest.approx(float(loss.detach() / len(batch)), rel=1e-5)
    for p, r in zip(actor.parameters(), ref, strict=True):
        assert_allclose(p.detach().numpy(), (r - 0.1 * r.grad).detach().numpy(), atol=1e-6)
    for p, b in zip(critic.parameters(), before_critic, strict=True):
        assert torch.equal(p.detach(), b)


def test_the_loops_name_themselves_and_the_argument_in_their_errors():
    """A failing call says which function and which argument ("reinforce: lr must be ...")."""
    from rl101 import _units

    env = gym.wrappers.TimeLimit(_Constant(), max_episode_steps=2)
    rng = np.random.default_rng(0)
    for kw, arg in (({"lr": -1.0}, "lr"), ({"beta": "x"}, "beta"), ({"max_steps": 0},
                                                                        "max_steps")):
        with pytest.raises((TypeError, ValueError), match=rf"^reinforce: {arg}\b"):
            pg.reinforce(env, n_episodes=1, rng=rng, **kw)
    with pytest.raises(TypeError, match=r"\breinforce\b"):
        pg.reinforce(env, n_episodes=1, rng=0)
    with pytest.raises(ValueError, match=r"^returns_to_go: gamma\b"):
        _units.returns_to_go([1.0], 1.5)
    with pytest.raises(ValueError, match=r"\bepsilon\b"):
        fa.semi_gradient_sarsa(_Line(2), fa.TileCoder([0.0], [1.0], 4, 1), n_episodes=1,
                               alpha=0.1, epsilon=2.0, rng=rng)
