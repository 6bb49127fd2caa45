"""Tests of rl101.dqn: targets, loss and its gradient, target-network updates, replay memories,
the training loop (termination vs truncation, reproducibility, a one-hot grid solved as value
iteration does) and the maximization-bias example."""

from __future__ import annotations

import time

import gymnasium as gym
import numpy as np
import pytest
import torch
from numpy.testing import assert_allclose, assert_array_equal
from scipy import stats

from rl101 import dp, dqn
from rl101.mdp import from_gymnasium


def _net(seed=0, obs_dim=3, n_actions=4, hidden=8, dtype=torch.float64):
    return dqn.QNetwork(obs_dim, n_actions, hidden, dtype=dtype,
                        generator=torch.Generator().manual_seed(seed))


def _batch(rng, B=7, obs_dim=3, n_actions=4):
    return dqn.Batch(rng.normal(size=(B, obs_dim)), rng.integers(n_actions, size=B),
                     rng.normal(size=B), rng.normal(size=(B, obs_dim)),
                     (rng.random(B) < 0.4).astype(float), np.arange(B), np.ones(B))


# -------------------------------------------------------------------------------------------
# targets
# -------------------------------------------------------------------------------------------
def test_dqn_targets_by_hand():
    r = torch.tensor([1.0, -2.0, 0.5])
    next_q = torch.tensor([[0.0, 3.0], [5.0, -1.0], [2.0, 2.5]])
    done = torch.tensor([False, True, False])
    y = dqn.dqn_targets(r, next_q, done, 0.9)
    assert_allclose(y.numpy(), [1.0 + 0.9 * 3.0, -2.0, 0.5 + 0.9 * 2.5], rtol=1e-6)


def test_targets_properties_on_random_inputs():
    rng = np.random.default_rng(1)
    for _ in range(20):
        B, A = int(rng.integers(1, 30)), int(rng.integers(1, 6))
        r = torch.as_tensor(rng.normal(size=B))
        q1 = torch.as_tensor(rng.normal(size=(B, A)))
        q2 = torch.as_tensor(rng.normal(size=(B, A)))
        done = torch.as_tensor(rng.random(B) < 0.5)
        gamma = float(rng.choice([0.0, 0.5, 0.99, 1.0]))
        y = dqn.dqn_targets(r, q2, done, gamma).numpy()
        yd = dqn.double_dqn_targets(r, q1, q2, done, gamma).numpy()
        # terminal rows: the reward alone, for both
        assert_allclose(y[done.numpy()], r.numpy()[done.numpy()])
        assert_allclose(yd[done.numpy()], r.numpy()[done.numpy()])
        # non-terminal: r + gamma max Q^-, and double: Q^- at the online argmax
        live = ~done.numpy()
        assert_allclose(y[live], (r.numpy() + gamma * q2.numpy().max(1))[live])
        pick = q1.numpy().argmax(1)
        assert_allclose(yd[live], (r.numpy() + gamma * q2.numpy()[np.arange(B), pick])[live])
        # online == target: Double DQN is DQN; and double never exceeds vanilla
        assert_allclose(dqn.double_dqn_targets(r, q2, q2, done, gamma).numpy(), y)
        assert np.all(yd <= y + 1e-12)


def test_targets_reject_mismatched_shapes_and_bad_gamma():
    with pytest.raises(ValueError, match="gamma"):
        dqn.dqn_targets(torch.zeros(2), torch.zeros(2, 3), torch.zeros(2), 1.5)
    with pytest.raises(ValueError, match="same shape"):
        dqn.double_dqn_targets(torch.zeros(2), torch.zeros(2, 3), torch.zeros(2, 4),
                               torch.zeros(2), 0.9)
    with pytest.raises(ValueError, match="batch"):
        dqn.dqn_targets(torch.zeros(2), torch.zeros(3, 3), torch.zeros(2), 0.9)


# -------------------------------------------------------------------------------------------
# loss and gradient
# -------------------------------------------------------------------------------------------
def _hand_loss(q_net, target_net, batch, gamma, loss, double=False):
    """The loss written out with numpy, row by row (independent of dqn_loss's code)."""
    q = dqn.q_values(q_net, batch.obs)
    q2 = dqn.q_values(target_net, batch.next_obs)
    q2_on = dqn.q_values(q_net, batch.next_obs)
    total = 0.0
    for j in range(len(batch.reward)):
        nxt = q2[j, q2_on[j].argmax()] if double else q2[j].max()
        y = batch.reward[j] + (0.0 if batch.terminated[j] else gamma * nxt)
        u = y - q[j, batch.action[j]]
        total += u * u if loss == "mse" else (0.5 * u * u if abs(u) <= 1 else abs(u) - 0.5)
    return total / len(batch.reward)


@pytest.mark.parametrize("loss", ["mse", "huber"])
@pytest.mark.parametrize("double", [False, True])
def test_loss_value_matches_hand_computation(loss, double):
    rng = np.random.default_rng(2)
    q_net, target_net = _net(0), _net(1)
    batch = _batch(rng)
    batch = batch._replace(reward=batch.reward * 3)  # some |u| > 1 for the Huber branch
    got = dqn.dqn_loss(q_net, target_net, batch, 0.9, loss=loss, double=double)
    assert got.shape == ()
    assert_allclose(got.item(), _hand_loss(q_net, target_net, batch, 0.9, loss, double),
                    rtol=1e-10)


@pytest.mark.parametrize("loss", ["mse", "huber"])
def test_gradient_matches_finite_differences_and_skips_the_target(loss):
    rng = np.random.default_rng(3)
    q_net, target_net = _net(0), _net(1)
    for p in target_net.parameters():      # even if the target's parameters ask for it
        p.requires_grad_(True)
    batch = _batch(rng)
    value = dqn.dqn_loss(q_net, target_net, batch, 0.95, loss=loss)
    value.backward()
    assert all(p.grad is None for p in target_net.parameters()), "gradient reached the target"
    h = 1e-6
    for p in q_net.parameters():
        flat, grad = p.data.view(-1), p.grad.view(-1)
        for i in rng.choice(flat.numel(), size=min(6, flat.numel()), replace=False):
            old = flat[i].item()
            flat[i] = old + h
            up = _hand_loss(q_net, target_net, batch, 0.95, loss)
            flat[i] = old - h
            down = _hand_loss(q_net, target_net, batch, 0.95, loss)
            flat[i] = old
            assert_allclose(grad[i].item(), (up - down) / (2 * h), rtol=1e-5, atol=1e-8)


def test_loss_gathers_the_taken_action_and_weights():
    rng = np.random.default_rng(4)
    q_net, target_net = _net(0), _net(1)
    batch = _batch(rng)
    q = dqn.q_values(q_net, batch.obs)
    q_taken, y = dqn.q_and_targets(q_net, target_net, batch, 0.9)
    assert_allclose(q_taken.detach().numpy(), q[np.arange(len(q)), batch.action])
    assert not y.requires_grad
    w = rng.random(len(q))
    weighted = dqn.dqn_loss(q_net, target_net, batch, 0.9, loss="mse", weight=w).item()
    u = y.numpy() - q_taken.detach().numpy()
    assert_allclose(weighted, np.mean(w * u * u), rtol=1e-10)
    with pytest.raises(ValueError, match="loss"):
        dqn.dqn_loss(q_net, target_net, batch, 0.9, loss="l1")


# -------------------------------------------------------------------------------------------
# target network
# -------------------------------------------------------------------------------------------
def test_hard_update_copies_not_aliases():
    q_net, target_net = _net(0), _net(1)
    dqn.hard_update(target_net, q_net)
    for t, p in zip(target_net.parameters(), q_net.parameters(), strict=True):
        assert_array_equal(t.detach().numpy(), p.detach().numpy())
        assert t.data_ptr() != p.data_ptr()
    before = [t.detach().clone() for t in target_net.parameters()]
    with torch.no_grad():
        for p in q_net.parameters():
            p.add_(1.0)
    for t, b in zip(target_net.parameters(), before, strict=True):
        assert_array_equal(t.detach().numpy(), b.numpy())


def test_polyak_update_formula():
    q_net, target_net = _net(0), _net(1)
    old = [t.detach().clone() for t in target_net.parameters()]
    dqn.polyak_update(target_net, q_net, 0.1)
    for t, o, p in zip(target_net.parameters(), old, q_net.parameters(), strict=True):
        assert_allclose(t.detach().numpy(), 0.1 * p.detach().numpy() + 0.9 * o.numpy(),
                        rtol=1e-12)
    dqn.polyak_update(target_net, q_net, 1.0)
    for t, p in zip(target_net.parameters(), q_net.parameters(), strict=True):
        assert_array_equal(t.detach().numpy(), p.detach().numpy())
    with pytest.raises(ValueError, match="tau"):
        dqn.polyak_update(target_net, q_net, 1.5)


def test_network_built_from_a_generator_is_reproducible_and_touches_no_global_state():
    state = torch.get_rng_state()
    a, b, c = _net(5), _net(5), _net(6)
    assert torch.equal(state, torch.get_rng_state())
    for pa, pb in zip(a.parameters(), b.parameters(), strict=True):
        assert torch.equal(pa, pb)
    assert any(not torch.equal(pa, pc) for pa, pc in zip(a.parameters(), c.parameters(),
                                                          strict=True))


def test_torch_threads_restores():
    before = torch.get_num_threads()
    with dqn.torch_threads(1):
        assert torch.get_num_threads() == 1
    assert torch.get_num_threads() == before


# -------------------------------------------------------------------------------------------
# replay memories
# -------------------------------------------------------------------------------------------
def test_replay_buffer_fifo_and_filled_slots_only():
    buf = dqn.ReplayBuffer(5, 2)
    for i in range(3):
        buf.add([i, i], i % 2, float(i), [i + 1, i + 1], i == 2)
    assert len(buf) == 3
    batch = buf.sample(500, np.random.default_rng(0))
    assert set(batch.reward.tolist()) == {0.0, 1.0, 2.0}      # never an empty slot
    for i in range(3, 8):
        buf.add([i, i], 0, float(i), [i + 1, i + 1], False)
    assert len(buf) == 5
    assert sorted(buf.reward.tolist()) == [3.0, 4.0, 5.0, 6.0, 7.0]   # the two oldest overwritten
    assert_array_equal(buf.obs[0], [5.0, 5.0])                    # 5 went to slot 0
    b = buf.sample(64, np.random.default_rng(1))
    assert_array_equal(b.obs[:, 0], b.reward)                     # fields stay aligned
    assert_array_equal(b.next_obs[:, 0], b.reward + 1)
    with pytest.raises(ValueError, match="empty"):
        dqn.ReplayBuffer(3, 1).sample(2, np.random.default_rng(0))


def test_replay_buffer_uniform_chi_square_and_reproducible():
    buf = dqn.ReplayBuffer(50, 1)
    for i in range(70):                                           # wrapped around once
        buf.add([i], 0, float(i), [i], False)
    rng = np.random.default_rng(8)
    idx = np.concatenate([buf.sample(100, rng).index for _ in range(200)])   # 20,000 draws
    counts = np.bincount(idx, minlength=50)
    assert counts.size == 50
    assert stats.chisquare(counts).pvalue > 1e-3
    a = buf.sample(32, np.random.default_rng(9))
    b = buf.sample(32, np.random.default_rng(9))
    assert_array_equal(a.index, b.index)


def test_prioritized_sampling_is_proportional_with_importance_weights():
    buf = dqn.PrioritizedReplayBuffer(8, 1, alpha=0.7)
    for i in range(6):
        buf.add([i], 0, float(i), [i], False)
    td = np.array([0.1, 2.0, 0.5, 1.0, 0.0, 3.0])
    buf.update_priorities(np.arange(6), td)
    p = (np.abs(td) + buf.eps) ** 0.7
    P = p / p.sum()
    assert_allclose(buf.probabilities(), P)
    rng = np.random.default_rng(10)
    batches = [buf.sample(100, rng, beta=0.5) for _ in range(300)]
    idx = np.concatenate([b.index for b in batches])
    counts = np.bincount(idx, minlength=6)
    assert counts[4] <= 2                                          # priority ~ eps^alpha
    keep = P > 1e-3
    assert stats.chisquare(counts[keep], P[keep] / P[keep].sum() * counts[keep].sum()).pvalue > 1e-3
    w = batches[0].weight
    expect = (6 * P[batches[0].index]) ** -0.5 / (6 * P.min()) ** -0.5
    assert_allclose(w, expect, rtol=1e-5)
    # a new transition gets the largest priority so far
    buf.add([6], 0, 6.0, [6], False)
    assert buf.priority[6] == pytest.approx(3.0 + buf.eps)


# -------------------------------------------------------------------------------------------
# the training loop
# -------------------------------------------------------------------------------------------
class _Constant(gym.Env):
    """One observation, one action, reward 1 per step; ends after 5 steps, either by
    termination (``terminate=True``) or by a time limit (truncation)."""

    def __init__(self, terminate: bool):
        self.observation_space = gym.spaces.Box(0.0, 1.0, (1,), dtype=np.float32)
        self.action_space = gym.spaces.Discrete(1)
        self.terminate = terminate

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        self.t = 0
        return np.ones(1, dtype=np.float32), {}

    def step(self, action):
        self.t += 1
        end = self.t == 5
        return (np.ones(1, dtype=np.float32), 1.0, end and self.terminate,
                end and not self.terminate, {})


_FAST = dict(hidden=16, lr=1e-2, batch_size=32, learning_starts=50, train_freq=1,
             gradient_steps=1, target_update=25, loss="mse", epsilon=0.0)


@pytest.mark.parametrize("terminate, expected", [(False, 2.0), (True, 1.0 / 0.6)])
def test_truncation_bootstraps_and_termination_does_not(terminate, expected):
    # gamma = 0.5, reward 1 forever: truncation bootstraps, Q = 1 / (1 - 0.5) = 2; if the
    # 5th step is terminal, Q = 0.8 (1 + 0.5 Q) + 0.2 = 1 / 0.6 (the state cannot tell)
    trained = dqn.dqn(_Constant(terminate), n_steps=800, rng=np.random.default_rng(0),
                      gamma=0.5, **_FAST)
    assert_allclose(trained.q(np.ones(1))[0], expected, atol=0.1)   # the two differ by 1/3
    assert np.all(trained.history["terminated"] == terminate)
    assert_array_equal(trained.history["length"], 5)
    assert_array_equal(trained.history["step"], 5 * np.arange(1, 161))


def _grid_run(seed, n_steps=1500):
    env = gym.make("FrozenLake-v1", is_slippery=False)
    return env, dqn.dqn(env, n_steps=n_steps, rng=np.random.default_rng(seed), gamma=0.9,
                        hidden=64, lr=3e-3, batch_size=64, learning_starts=200, train_freq=1,
                        gradient_steps=1, target_update=50, exploration_fraction=0.6,
                        final_epsilon=0.1, buffer_size=5000)


def test_reproducible_from_rng():
    env = _Constant(False)
    a, b = (dqn.dqn(env, n_steps=300, rng=np.random.default_rng(3), gamma=0.5,
                    **{**_FAST, "epsilon": 0.3}) for _ in range(2))
    c = dqn.dqn(env, n_steps=300, rng=np.random.default_rng(4), gamma=0.5,
                **{**_FAST, "epsilon": 0.3})
    assert_array_equal(a.history, b.history)
    assert_array_equal(a.losses, b.losses)
    assert not np.array_equal(a.losses, c.losses)


def test_one_hot_frozenlake_greedy_policy_is_value_iterations():
    env, trained = _grid_run(0)
    mdp = from_gymnasium(env, gamma=0.9)
    Q_star = dp.q_from_v(mdp, dp.value_iteration(mdp, tol=1e-10).V)
    Q, pi = trained.greedy_table(16)
    live = np.flatnonzero(~mdp.terminal)
    # the greedy action is optimal in every non-terminal state (ties: any maximiser)
    assert_array_equal(Q_star[live, pi[live]], Q_star[live].max(axis=1))
    assert_allclose(Q.max(axis=1)[live], Q_star[live].max(axis=1), atol=0.1)
    assert trained.act(0) == pi[0]
    # the history is consistent: the steps at which episodes ended add up
    assert_array_equal(np.cumsum(trained.history["length"]), trained.history["step"])
    # greedy rollouts reach the goal
    assert_array_equal(dqn.evaluate(env, trained.act, n_episodes=2, seed=0), [1.0, 1.0])


def test_double_and_prioritized_variants_run_and_callback_stops():
    seen = []

    def stop_after_two(step, trained):
        seen.append((step, len(trained.losses)))
        return StopIteration if len(seen) == 2 else step

    trained = dqn.dqn(_Constant(False), n_steps=600, rng=np.random.default_rng(5), gamma=0.5,
                      double=True, prioritized=True, callback=stop_after_two,
                      callback_every=100, **_FAST)
    assert [s for s, _ in seen] == [100, 200]
    assert trained.info["steps"] == 200 and trained.info["evaluations"][0] == (100, 100)
    assert len(trained.losses) == 151


def _initial_net(seed, obs_dim=1, n_actions=1, hidden=16):
    """The network dqn() starts from: its first draw from ``default_rng(seed)``."""
    return dqn.QNetwork(obs_dim, n_actions, hidden,
                        generator=dqn.torch_generator(np.random.default_rng(seed)))


def _params(net):
    return [p.detach().clone().numpy() for p in net.parameters()]


@pytest.mark.parametrize("tau", [1.0, 0.3])
def test_loop_target_update_is_a_hard_copy_at_rate_one_and_polyak_below(tau):
    # one target update, after the last of 60 steps: theta^- = tau theta + (1 - tau) theta_0
    t = dqn.dqn(_Constant(False), n_steps=60, rng=np.random.default_rng(2), gamma=0.5,
                **{**_FAST, "learning_starts": 10, "target_update": 60}, tau=tau)
    assert len(t.losses) == 51
    theta0 = _params(_initial_net(2))
    for target, q, p0 in zip(_params(t.target_net), _params(t.q_net), theta0, strict=True):
        assert not np.allclose(q, p0)            # the online network did move
        assert_allclose(target, tau * q + (1 - tau) * p0, rtol=1e-5, atol=1e-6)
    # every C steps, not only at the end: C = 50 updates at steps 50 only (60 is not a multiple)
    t50 = dqn.dqn(_Constant(False), n_steps=60, rng=np.random.default_rng(2), gamma=0.5,
                  **{**_FAST, "learning_starts": 10, "target_update": 50}, tau=1.0)
    assert not all(np.allclose(a, b) for a, b in zip(_params(t50.target_net),
                                                     _params(t50.q_net), strict=True))


def test_keep_best_returns_the_best_evaluated_network_and_says_so():
    def run(keep_best):
        scores, saved = iter([1.0, 5.0, 3.0, 5.0]), {}

        def score(step, trained):
            saved[step] = _params(trained.q_net)
            return next(scores)
        t = dqn.dqn(_Constant(False), n_steps=400, rng=np.random.default_rng(7), gamma=0.5,
                    callback=score, callback_every=100, keep_best=keep_best, **_FAST)
        return t, saved

    t, saved = run(True)
    # the first of the two evaluations scoring 5 (step 200), not the final network (400)
    assert t.info["kept"] == "best" and t.info["best"] == (200, 5.0)
    for p, s200, s400, f in zip(_params(t.q_net), saved[200], saved[400],
                                _params(t.info["final_q_net"]), strict=True):
        assert_array_equal(p, s200)
        assert_array_equal(f, s400)
    assert not all(np.array_equal(a, b) for a, b in zip(saved[200], saved[400], strict=True))
    assert t.info["evaluations"] == [(100, 1.0), (200, 5.0), (300, 3.0), (400, 5.0)]
    # the default returns the final network, and says so
    t, saved = run(False)
    assert t.info["kept"] == "final" and "best" not in t.info
    for p, s400 in zip(_params(t.q_net), saved[400], strict=True):
        assert_array_equal(p, s400)
    with pytest.raises(ValueError, match="keep_best"):
        dqn.dqn(_Constant(False), n_steps=10, rng=np.random.default_rng(0), keep_best=True)
    with pytest.raises(TypeError, match="number"):
        dqn.dqn(_Constant(False), n_steps=10, rng=np.random.default_rng(0), keep_best=True,
                callback=lambda step, t: "good", callback_every=5)


def test_learning_rate_schedule_is_read_while_training():
    from rl101 import schedules

    # Adam's step is about lr: 1e-30 freezes the float32 weights after step 200
    saved = {}

    def keep(step, trained):
        saved[step] = _params(trained.q_net)

    def run(lr, **kw):
        return dqn.dqn(_Constant(False), n_steps=300, rng=np.random.default_rng(1), gamma=0.5,
                       callback=keep, callback_every=100, **{**_FAST, "lr": lr}, **kw)

    frozen = schedules.FunctionSchedule(lambda t: 1e-2 if t < 200 else 1e-30, per="step")
    t = run(frozen)
    assert not all(np.array_equal(a, b) for a, b in zip(saved[100], saved[200], strict=True))
    for a, b in zip(saved[200], _params(t.q_net), strict=True):
        assert_array_equal(a, b)
    # final_lr: a linear decay from lr over the run; final_lr = lr is the constant lr
    same, const = run(1e-2, final_lr=1e-2), run(1e-2, final_lr=None)
    assert_array_equal(same.losses, const.losses)
    decayed = run(1e-2, final_lr=0.0)
    assert_array_equal(decayed.losses[:1], const.losses[:1])   # lr(50) differs by 1/6 only
    assert not np.array_equal(decayed.losses, const.losses)
    assert_array_equal(run(1e-2).losses, decayed.losses)        # the default decays to 0
    for bad in (dict(final_lr=-1.0), dict(final_lr=0.1)):
        with pytest.raises(ValueError, match="final_lr"):
            dqn.dqn(_Constant(False), n_steps=10, rng=np.random.default_rng(0),
                    **{"lr": 1e-2, **bad})
    with pytest.raises(TypeError, match="final_lr"):
        dqn.dqn(_Constant(False), n_steps=10, rng=np.random.default_rng(0), final_lr="zero")


def test_loop_equals_the_algorithm_written_out_by_hand():
    """One state, one action: every minibatch is the same transition (x = 1, a = 0, r = 1,
    x' = 1, not terminal), so the loop's arithmetic can be replayed step by step from the
    tested units -- Adam with zero_grad, gradient clipping (0.05: it binds), the learning rate
    decaying linearly to 0 over n_steps, a target copy every 20 steps. A dropped zero_grad or
    clip, a wrong decay length or target cadence changes the losses."""
    n, gamma, lr, clip = 120, 0.5, 1e-2, 0.05
    kw = dict(hidden=16, lr=lr, final_lr=0.0, batch_size=8, learning_starts=30, train_freq=3,
              gradient_steps=2, target_update=20, loss="mse", epsilon=0.0, max_grad_norm=clip,
              double=False)
    t = dqn.dqn(_Constant(False), n_steps=n, rng=np.random.default_rng(9), gamma=gamma, **kw)
    q_net = _initial_net(9)
    target = _initial_net(9)
    opt = dqn._adam(q_net.parameters(), lr)
    one = np.ones((8, 1), dtype=np.float32)
    batch = (one, np.zeros(8, dtype=np.int64), np.ones(8, dtype=np.float32), one,
             np.zeros(8, dtype=np.float32))
    losses, clipped = [], 0
    for step in range(n):
        if step + 1 >= 30 and (step + 1) % 3 == 0:
            for g in opt.param_groups:
                g["lr"] = lr * (1 - step / n)
            for _ in range(2):
                value = dqn.dqn_loss(q_net, target, batch, gamma, loss="mse")
                opt.zero_grad()
                value.backward()
                clipped += float(torch.nn.utils.clip_grad_norm_(q_net.parameters(), clip)) > clip
                opt.step()
                losses.append(value.item())
        if (step + 1) % 20 == 0:
            dqn.hard_update(target, q_net)
    assert clipped > 0                       # the clip binds, so dropping it shows
    assert_allclose(t.losses, losses, rtol=1e-5, atol=1e-7)
    for a, b in zip(_params(t.q_net), _params(q_net), strict=True):
        assert_allclose(a, b, rtol=1e-5, atol=1e-6)


def test_loop_calls_the_tested_loss(monkeypatch):
    """dqn() computes every gradient step's loss with dqn_loss (what the unit tests check),
    with the loop's double / loss / importance weights, and feeds its TD errors to the
    priorities."""
    calls, real = [], dqn.dqn_loss

    def spy(*args, **kwargs):
        out = real(*args, **kwargs)
        calls.append((kwargs, out))
        return out
    monkeypatch.setattr(dqn, "dqn_loss", spy)
    t = dqn.dqn(_Constant(False), n_steps=120, rng=np.random.default_rng(5), gamma=0.5,
                double=True, prioritized=True, **_FAST)
    assert len(calls) == t.info["updates"] == len(t.losses) == 71
    assert all(k["double"] and k["loss"] == "mse" and k["weight"] is not None
               for k, _ in calls)
    assert_allclose(t.losses, [v.item() for _, (v, _) in calls])


def test_dqn_loss_returns_the_td_errors():
    rng = np.random.default_rng(4)
    q_net, target_net, batch = _net(0), _net(1), _batch(rng)
    value, delta = dqn.dqn_loss(q_net, target_net, batch, 0.9, double=True, loss="mse",
                                return_td_errors=True)
    q, y = dqn.q_and_targets(q_net, target_net, batch, 0.9, double=True)
    assert_allclose(delta, (y - q).detach().numpy(), rtol=1e-12)
    assert_allclose(value.item(), np.mean(delta ** 2), rtol=1e-12)
    assert value.requires_grad and isinstance(delta, np.ndarray)


# -- the switches of the ablation (rl101.bench.dqn_ablation): replay, target network, network
_SWITCH = dict(hidden=16, lr=1e-2, final_lr=None, batch_size=8, buffer_size=1000,
               learning_starts=30, train_freq=1, gradient_steps=1, exploration_fraction=0.5,
               final_epsilon=0.1)


def _cartpole(n_steps=120, seed=3, **kw):
    return dqn.dqn(gym.make("CartPole-v1"), n_steps=n_steps, rng=np.random.default_rng(seed),
                   **{**_SWITCH, **kw})


def _same_nets(a, b):
    return all(np.array_equal(x, y) for x, y in zip(_params(a), _params(b), strict=True))


def test_no_target_network_is_a_copy_after_every_step():
    """target_network=False computes the targets with the online network itself; with one
    gradient step per environment step that is exactly a hard copy after every step
    (target_update=1): the same weights, bit for bit. A switch that still used the (rarely
    copied) target network of target_update=50 would train another network."""
    off = _cartpole(target_network=False, target_update=50)
    every = _cartpole(target_update=1)
    rare = _cartpole(target_update=50)
    assert off.target_net is off.q_net
    assert _same_nets(off.q_net, every.q_net)
    assert_array_equal(off.losses, every.losses)
    assert not _same_nets(off.q_net, rare.q_net)


def test_no_replay_draws_from_the_last_batch_only(monkeypatch):
    """replay=False keeps only the last batch_size transitions (a memory of batch_size):
    the same run as buffer_size=batch_size, and another network than full replay."""
    spied = []

    class Spy(dqn.ReplayBuffer):
        def sample(self, batch_size, rng):
            spied.append((self.capacity, self.size))
            return super().sample(batch_size, rng)

    monkeypatch.setattr(dqn, "ReplayBuffer", Spy)
    off = _cartpole(replay=False)
    monkeypatch.undo()
    assert {c for c, _ in spied} == {8} and max(n for _, n in spied) == 8
    small = _cartpole(buffer_size=8)
    full = _cartpole()
    assert _same_nets(off.q_net, small.q_net)
    assert not _same_nets(off.q_net, full.q_net)


def test_q_network_builds_the_online_network():
    built = []

    def wide(obs_dim, n_actions, hidden, *, generator):
        built.append((obs_dim, n_actions, hidden))
        return dqn.QNetwork(obs_dim, n_actions, (hidden, 2 * hidden), generator=generator)

    t = _cartpole(n_steps=60, q_network=wide)
    assert built == [(4, 2, 16)]
    assert t.q_net.net[2].out_features == 32 and t.target_net.net[2].out_features == 32
    assert t.target_net is not t.q_net


def test_dqn_switches_are_checked():
    env, rng = _Constant(False), np.random.default_rng(0)
    with pytest.raises(TypeError, match="dqn: replay must be True or False"):
        dqn.dqn(env, n_steps=10, rng=rng, replay="no")
    with pytest.raises(TypeError, match="dqn: target_network must be True or False"):
        dqn.dqn(env, n_steps=10, rng=rng, target_network=0)
    with pytest.raises(ValueError, match="prioritized replay needs the replay memory"):
        dqn.dqn(env, n_steps=10, rng=rng, replay=False, prioritized=True)
    with pytest.raises(TypeError, match="q_network"):
        dqn.dqn(env, n_steps=10, rng=rng, q_network="dueling")


def test_dqn_returns_the_shared_trained_type():
    from rl101 import _deep

    t = _cartpole(n_steps=40)
    assert dqn.Trained is _deep.Trained and isinstance(t, _deep.Trained)
    assert t.kind == "q" and list(t.networks) == ["q_net", "target_net"]
    obs = np.array([0.01, 0.0, -0.02, 0.0])
    assert t.act(obs) == int(np.argmax(t.q(obs)))


def test_dqn_rejects_bad_input():
    with pytest.raises(TypeError, match="Discrete action"):
        dqn.dqn(gym.make("Pendulum-v1"), n_steps=10, rng=np.random.default_rng(0))
    with pytest.raises(TypeError, match="rng"):
        dqn.dqn(_Constant(False), n_steps=10, rng=0)
    with pytest.raises(ValueError, match="gamma"):
        dqn.dqn(_Constant(False), n_steps=10, rng=np.random.default_rng(0), gamma=2.0)


def test_one_hot_wrapper():
    env = dqn.OneHot(gym.make("FrozenLake-v1"))
    obs, _ = env.reset(seed=0)
    assert obs.shape == (16,) and obs[0] == 1.0 and obs.sum() == 1.0
    with pytest.raises(ValueError, match="Discrete"):
        dqn.OneHot(gym.make("CartPole-v1"))


# -------------------------------------------------------------------------------------------
# maximization bias (Sutton & Barto, example 6.7)
# -------------------------------------------------------------------------------------------
def test_maximization_bias_double_q_goes_left_less():
    rng = np.random.default_rng(6)
    q = dqn.maximization_bias(n_runs=2000, n_episodes=100, double=False, rng=rng)
    d = dqn.maximization_bias(n_runs=2000, n_episodes=100, double=True, rng=rng)
    assert_allclose([q[0], d[0]], [0.5, 0.5], atol=0.05)   # no preference at first
    assert q[5:40].mean() > 0.6                            # the bias: far above 5 %
    assert d[5:40].mean() < q[5:40].mean() - 0.2
    assert d[80:].mean() < 0.15


# -------------------------------------------------------------------------------------------
# the benchmarks' helpers (rl101.bench.dqn, rl101.bench.mountaincar): small, no training
# -------------------------------------------------------------------------------------------
def test_bench_greedy_mean_runs_episodes_side_by_side():
    """The batched evaluation equals the mean of the 10 episodes run one at a time with the
    same seeds (a fixed policy: push toward the pole's lean)."""
    from rl101.bench.dqn import greedy_mean

    def lean(obs):  # (k, 4) -> (k,)
        return (np.asarray(obs)[:, 2] > 0).astype(int)

    one_by_one = []
    for k in range(10):
        env = gym.make("CartPole-v1")
        obs, _ = env.reset(seed=10_000 * (k + 1) + 3)
        total, done = 0.0, False
        while not done:
            obs, r, term, trunc, _ = env.step(int(lean(obs[None])[0]))
            total, done = total + r, term or trunc
        one_by_one.append(total)
    assert_allclose(greedy_mean(lean, 3), np.mean(one_by_one))
    assert greedy_mean(lambda obs: np.zeros(len(obs), dtype=int), 0) < 20  # always left falls


def _record(learner, recipe, seed, curve, final, budget=50_000):
    from rl101.bench.dqn import THRESHOLD
    first = next((st for st, v in curve if v >= THRESHOLD), None)
    return {"learner": learner, "recipe": recipe, "seed": seed, "budget": budget,
            "seconds": 30.0, "cpu": 20.0 + seed, "train_cpu": 18.0, "cpu_per_1k": 0.36,
            "load_start": 1.0, "load_end": 2.0, "curve": curve, "first_reach": first,
            "final": final, "final_ok": final >= THRESHOLD, "steps": first}


def test_bench_tables_from_records(tmp_path, capsys):
    """Both readings per learner: a seed that reached 475 and collapsed counts for the first
    reach, not for the final policy; the JSON document keeps the curves and its metadata."""
    import json

    from rl101.bench import dqn as bench

    rows = [_record("rl101", "default", 1, [[1000, 200.0], [2000, 500.0]], 500.0),
            _record("rl101", "default", 0, [[1000, 480.0], [2000, 120.0]], 120.0),
            _record("SB3", None, 0, [[1000, 30.0], [2000, 90.0]], 90.0)]
    lines = tmp_path / "runs.jsonl"
    lines.write_text("".join(json.dumps(r) + "\n" for r in rows))
    bench.main(["--report", str(lines)])
    out = capsys.readouterr().out
    row = next(line for line in out.splitlines() if line.startswith("rl101:default"))
    # final 1/2 (seed 0 collapsed to 120), first reach 2/2, seed order 0, 1
    assert row.split()[1:3] == ["1/2", "2/2"] and "120 500 | 1k 2k" in row
    assert "SB3" in out and "50,000 steps" in out
    doc_path = tmp_path / "doc.json"
    bench.main(["--collect", str(lines), "--json", str(doc_path)])
    doc = json.loads(doc_path.read_text())
    assert {"command", "commit", "date", "machine", "versions", "runs", "summary"} <= set(doc)
    s = doc["summary"]["rl101:default@50000"]
    assert (s["final_ok"], s["first_ok"], s["seeds"]) == (1, 2, [0, 1])
    assert doc["runs"][1]["curve"] == [[1000, 480.0], [2000, 120.0]]
    bench.main(["--report", str(doc_path)])            # the document reads back
    assert "1/2" in capsys.readouterr().out


def test_bench_run_records_first_reach_final_and_curve():
    """A tiny run of the benchmark's runner: the curve has one evaluation per eval_every
    steps, the final reading is the last evaluation (the returned network), CPU per 1k."""
    from rl101.bench.dqn import run_rl101

    r = run_rl101(0, 600, 300, hidden=16, learning_starts=100, train_freq=50,
                  gradient_steps=2)
    assert [st for st, _ in r["curve"]] == [300, 600]
    assert r["final"] == r["curve"][-1][1] and r["final_ok"] == (r["final"] >= 475)
    assert r["first_reach"] is None or r["first_reach"] in (300, 600)
    assert r["cpu_per_1k"] > 0 and r["cpu"] >= r["train_cpu"] > 0


def test_bench_mountaincar_discretise_and_summary():
    from rl101.bench.mountaincar import Discretise, run_tabular, summary, table

    env = Discretise(gym.make("MountainCar-v0"), (4, 5))
    assert env.observation_space.n == 20
    low, high = env.unwrapped.observation_space.low, env.unwrapped.observation_space.high
    assert env.observation(low) == 0 and env.observation(high) == 19
    assert env.observation([low[0], high[1]]) == 4           # first row, last column
    s = summary([200, 150, 200, 90], [False, True, False, True], [200, 350, 550, 640], 600)
    assert s == {"episodes": 4, "successes": 2, "last_episodes": 2, "last_successes": 1,
                 "last_mean_steps": 145.0, "first_success_step": 350}
    r = run_tabular(0, 500)               # 3 episodes of at most 200 steps
    assert r["episodes"] == 3 and 0 <= r["greedy_successes"] <= 10
    text = table([dict(r, learner="tabular Q", seed=0, budget=500)])
    assert "tabular Q" in text and "500 environment steps" in text


# -- dqn()'s defaults are the documented recipe (a default changed in the signature alone, as a
# mutation tester does, changes the run: the signature's defaults are not read by any other test)
#: the documented defaults (the docstring, chapter 8, rl101.bench.dqn: the zoo's recipe with
#: Double DQN, a learning rate decaying to 0, and batches of 128 with 64 gradient steps)
DOCUMENTED_DEFAULTS = dict(
    double=True, gamma=0.99, hidden=256, lr=2.3e-3, final_lr=0.0, batch_size=128,
    buffer_size=100_000, learning_starts=1000, train_freq=256, gradient_steps=64,
    target_update=10, tau=1.0, epsilon=None, exploration_fraction=0.16, final_epsilon=0.04,
    loss="huber", max_grad_norm=10.0, prioritized=False, priority_alpha=0.6,
    priority_beta=0.4, threads=1, progress=False, callback=None, callback_every=1000,
    keep_best=False, replay=True, target_network=True, q_network=None)


def test_dqn_defaults_are_the_documented_recipe():
    import inspect

    params = inspect.signature(dqn.dqn).parameters
    assert {k: p.default for k, p in params.items()
            if p.default is not inspect.Parameter.empty} == DOCUMENTED_DEFAULTS
    # and the run: 1,300 CartPole steps (two training phases, at steps 1,024 and 1,280) with
    # nothing passed and with every default passed, weight for weight
    def run(**kw):
        return dqn.dqn(gym.make("CartPole-v1"), n_steps=1300, rng=np.random.default_rng(11), **kw)

    a, b = run(), run(**DOCUMENTED_DEFAULTS)
    assert len(a.losses) == 2 * 64
    np.testing.assert_array_equal(a.losses, b.losses)
    np.testing.assert_array_equal(a.history["return"], b.history["return"])
    for p, q in zip(a.q_net.parameters(), b.q_net.parameters(), strict=True):
        assert torch.equal(p, q)
    # the defaults matter in that run: Double DQN off, or the zoo's batches, change it
    for change in (dict(double=False), dict(batch_size=64, gradient_steps=128)):
        c = run(**dict(DOCUMENTED_DEFAULTS, **change))
        assert not np.array_equal(a.losses[:len(c.losses)], c.losses[:len(a.losses)]), change


def test_dqn_runs_with_the_default_thread_count_of_one():
    seen = []
    dqn.dqn(_Constant(False), n_steps=20, rng=np.random.default_rng(0), **_FAST,
            callback=lambda step, t: seen.append(torch.get_num_threads()), callback_every=10)
    assert seen == [1, 1]


@pytest.mark.parametrize("bad, error, name", [
    (dict(exploration_fraction=2.0), ValueError, r"\bexploration_fraction\b"),
    (dict(epsilon=2.0), ValueError, r"\bepsilon\b"),
    (dict(callback=3), TypeError, r"\bcallback\b"),
    (dict(batch_size=0), ValueError, r"\bbatch_size\b"),
    (dict(buffer_size=0), ValueError, r"\bbuffer_size\b"),
    (dict(learning_starts=-1), ValueError, r"\blearning_starts\b"),
    (dict(lr=-1.0, final_lr=None), ValueError, r"\blr\b"),
])
def test_dqn_errors_name_the_argument(bad, error, name):
    with pytest.raises(error, match=name):
        dqn.dqn(_Constant(False), n_steps=5, rng=np.random.default_rng(0), **bad)


def test_dqn_records_episodes_time_and_a_frozen_target():
    # _Constant(True): every episode is 5 steps of reward 1, then terminated
    t0 = time.perf_counter()
    t = dqn.dqn(_Constant(True), n_steps=23, rng=np.random.default_rng(0), **_FAST)
    wall = time.perf_counter() - t0
    h = t.history
    assert h.dtype.names == ("return", "length", "terminated", "step")
    assert_array_equal(h["length"], [5, 5, 5, 5])
    assert_array_equal(h["return"], [5.0] * 4)
    assert_array_equal(h["step"], [5, 10, 15, 20]) and h["terminated"].all()
    assert 0.0 <= t.info["seconds"] <= wall
    assert t.info["steps"] == 23
    # the target network is computed, never trained: no gradient is kept for it
    assert not any(p.requires_grad for p in t.target_net.parameters())
    assert all(p.requires_grad for p in t.q_net.parameters())


def test_prioritized_replay_reads_its_exponent_at_the_step():
    from rl101 import schedules

    steps = []

    def beta(step):
        steps.append(step)
        return 0.4 + 0.6 * min(1.0, step / 100)

    dqn.dqn(_Constant(False), n_steps=80, rng=np.random.default_rng(0), prioritized=True,
            priority_beta=schedules.FunctionSchedule(beta, per="step"), **_FAST)
    # one read per gradient step, at the environment step of that gradient step
    assert steps == list(range(_FAST["learning_starts"] - 1, 80)), steps[:5]
