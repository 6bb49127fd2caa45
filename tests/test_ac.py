"""Tests of rl101.ac: TD errors, n-step returns, GAE, the actor-critic and PPO losses, SAC's
targets and policy, and seeded smoke runs of the learners (tiny budgets)."""

import gymnasium as gym
import numpy as np
import pytest
import torch

from rl101 import ac, traces


def _rollout(rng, T=12, N=None, p_end=0.25):
    shape = (T,) if N is None else (T, N)
    r = rng.normal(size=shape)
    v = rng.normal(size=shape)
    done = (rng.random(shape) < p_end).astype(float)
    term = done * (rng.random(shape) < 0.5)
    # a consistent critic: inside an episode V(x_{t+1}) is the next step's V(x_t); where an
    # episode ends, the final observation's value (0 if terminal: the critic's value there is
    # never used)
    nv = np.concatenate([v[1:], rng.normal(size=(1,) + shape[1:])])
    nv = np.where(done > 0, rng.normal(size=shape), nv)
    return r, v, nv, term, done


# -- td errors and n-step returns -----------------------------------------------------------
def test_td_errors_by_hand():
    # step 0 continues, step 1 is truncated (bootstraps), step 2 terminates (no bootstrap)
    r, v, nv = [1.0, 2.0, 3.0], [0.5, 0.5, 0.5], [2.0, 4.0, 8.0]
    d = ac.td_errors(r, v, nv, [0, 0, 1], gamma=0.5)
    np.testing.assert_allclose(d, [1 + 0.5 * 2 - 0.5, 2 + 0.5 * 4 - 0.5, 3 - 0.5])


def test_n_step_returns_by_hand():
    r = [1.0, 1.0, 1.0, 1.0]
    nv = [10.0, 10.0, 10.0, 10.0]
    term, done = [0, 1, 0, 0], [0, 1, 0, 0]           # episode 1: steps 0-1; then 2-3
    g = 0.5
    G2 = ac.n_step_returns(r, nv, term, done, gamma=g, n=2)
    np.testing.assert_allclose(G2, [1 + g, 1, 1 + g + g * g * 10, 1 + g * 10])
    G1 = ac.n_step_returns(r, nv, term, done, gamma=g, n=1)
    np.testing.assert_allclose(G1, [1 + g * 10, 1, 1 + g * 10, 1 + g * 10])
    # truncation instead of termination: the bootstrap stays
    Gt = ac.n_step_returns(r, nv, [0, 0, 0, 0], done, gamma=g, n=None)
    np.testing.assert_allclose(Gt[:2], [1 + g + g * g * 10, 1 + g * 10])


def test_n_step_returns_infinite_is_monte_carlo():
    rng = np.random.default_rng(0)
    r = rng.normal(size=6)
    done = term = np.array([0, 0, 0, 0, 0, 1.0])
    G = ac.n_step_returns(r, rng.normal(size=6), term, done, gamma=0.9, n=None)
    mc = [sum(0.9 ** (j - t) * r[j] for j in range(t, 6)) for t in range(6)]
    np.testing.assert_allclose(G, mc)
    np.testing.assert_allclose(ac.n_step_returns(r, r, term, done, gamma=0.9, n=100), mc)


# -- GAE -------------------------------------------------------------------------------------
@pytest.mark.parametrize("seed", range(5))
def test_gae_limits(seed):
    rng = np.random.default_rng(seed)
    r, v, nv, term, done = _rollout(rng)
    delta = ac.td_errors(r, v, nv, term, gamma=0.9)
    np.testing.assert_allclose(ac.gae(r, v, nv, term, done, gamma=0.9, lam=0.0), delta)
    G = ac.n_step_returns(r, nv, term, done, gamma=0.9, n=None)
    np.testing.assert_allclose(ac.gae(r, v, nv, term, done, gamma=0.9, lam=1.0), G - v,
                               atol=1e-12)


@pytest.mark.parametrize("lam", [0.3, 0.8, 0.95])
def test_gae_is_lambda_return_minus_v(lam):
    """A_t + V(x_t) = (1 - lam) sum_n lam^(n-1) G^(n) (+ the tail weight on the full return),
    episode by episode (Sutton & Barto, eq. 12.3)."""
    rng = np.random.default_rng(1)
    gamma = 0.95
    r, v, nv, term, done = _rollout(rng, T=15)
    A = ac.gae(r, v, nv, term, done, gamma=gamma, lam=lam)
    T = len(r)
    Gn = {n: ac.n_step_returns(r, nv, term, done, gamma=gamma, n=n) for n in range(1, T + 1)}
    for t in range(T):
        end = next((j for j in range(t, T) if done[j]), T - 1)   # last step of the sum
        m = end - t + 1                                           # steps to the end
        lam_ret = sum((1 - lam) * lam ** (n - 1) * Gn[n][t] for n in range(1, m))
        lam_ret += lam ** (m - 1) * Gn[m][t]
        np.testing.assert_allclose(A[t] + v[t], lam_ret, atol=1e-10)


def test_gae_matches_offline_td_lambda_traces():
    """Offline TD(lambda) with chapter 6's accumulating traces and a fixed V: the summed
    updates sum_t delta_t e_t(s) equal sum_{t: x_t = s} (G^lambda_t - V(x_t))."""
    rng = np.random.default_rng(2)
    S, T, gamma, lam = 4, 20, 0.9, 0.7
    V = rng.normal(size=S)
    states = rng.integers(S, size=T + 1)
    r = rng.normal(size=T)
    done = term = np.r_[np.zeros(T - 1), 1.0]
    v, nv = V[states[:-1]], np.where(term > 0, 0.0, V[states[1:]])
    delta = ac.td_errors(r, v, nv, term, gamma=gamma)
    e, backward = np.zeros(S), np.zeros(S)
    for t in range(T):
        e = traces.trace_update(e, int(states[t]), gamma=gamma, lam=lam)
        backward += delta[t] * e
    A = ac.gae(r, v, nv, term, done, gamma=gamma, lam=lam)
    forward = np.bincount(states[:-1], weights=A, minlength=S)
    np.testing.assert_allclose(backward, forward, atol=1e-10)


def test_gae_resets_at_episode_boundaries():
    rng = np.random.default_rng(3)
    r, v, nv, _, _ = _rollout(rng, T=10)
    done = np.zeros(10)
    done[4] = 1.0
    term = done.copy()
    A = ac.gae(r, v, nv, term, done, gamma=0.99, lam=0.95)
    r2 = r.copy()
    r2[5:] += 100.0                       # the next episode's rewards change ...
    A2 = ac.gae(r2, v, nv, term, done, gamma=0.99, lam=0.95)
    np.testing.assert_allclose(A2[:5], A[:5])            # ... not this episode's advantages
    # truncation at step 4: the bootstrap V(x_5) = nv[4] enters, the next episode does not
    At = ac.gae(r2, v, nv, np.zeros(10), done, gamma=0.99, lam=0.95)
    np.testing.assert_allclose(At[4], r[4] + 0.99 * nv[4] - v[4])


def test_gae_columns_are_independent():
    rng = np.random.default_rng(4)
    r, v, nv, term, done = _rollout(rng, T=9, N=3)
    A = ac.gae(r, v, nv, term, done, gamma=0.9, lam=0.8)
    for i in range(3):
        np.testing.assert_allclose(
            A[:, i], ac.gae(r[:, i], v[:, i], nv[:, i], term[:, i], done[:, i], gamma=0.9,
                            lam=0.8))


def test_gae_rejects_bad_input():
    with pytest.raises(ValueError, match="shape"):
        ac.gae([1.0, 2.0], [0.0], [0.0, 0.0], [0, 0], [0, 0], gamma=0.9, lam=0.9)
    with pytest.raises(ValueError, match="lam"):
        ac.gae([1.0], [0.0], [0.0], [0], [0], gamma=0.9, lam=1.5)
    with pytest.raises(ValueError, match="NaN"):
        ac.gae([np.nan], [0.0], [0.0], [0], [0], gamma=0.9, lam=0.5)


# -- losses ---------------------------------------------------------------------------------
def _nets(seed=0):
    g = torch.Generator().manual_seed(seed)
    return ac.MLP(4, 3, 16, generator=g), ac.MLP(4, 1, 16, generator=g)


def test_actor_critic_loss_sends_no_actor_gradient_into_the_critic():
    actor, critic = _nets()
    x = torch.randn(7, 4, generator=torch.Generator().manual_seed(1))
    a = torch.tensor([0, 1, 2, 0, 1, 2, 0])
    target = torch.randn(7, generator=torch.Generator().manual_seed(2))
    logp = torch.log_softmax(actor(x), -1).gather(1, a[:, None])[:, 0]
    v = critic(x)[:, 0]
    loss = ac.actor_critic_loss(logp, v, target, value_coef=0.0)
    loss.backward()
    assert all(p.grad is None or torch.all(p.grad == 0) for p in critic.parameters())
    # the actor's gradient is -mean((G - V) grad log pi) with G - V a constant
    g_actor = [p.grad.clone() for p in actor.parameters()]
    actor.zero_grad()
    logp2 = torch.log_softmax(actor(x), -1).gather(1, a[:, None])[:, 0]
    (-((target - v.detach()) * logp2).mean()).backward()
    for g1, p in zip(g_actor, actor.parameters(), strict=True):
        np.testing.assert_allclose(g1.numpy(), p.grad.numpy(), rtol=1e-5, atol=1e-7)


def test_actor_critic_loss_value_term_and_entropy_sign():
    logp = torch.tensor([-1.0, -2.0], requires_grad=True)
    v = torch.tensor([0.5, 1.0], requires_grad=True)
    G = torch.tensor([1.5, 0.0])
    ent = torch.tensor([0.7, 0.3])
    loss = ac.actor_critic_loss(logp, v, G, value_coef=0.5, beta=0.1, entropy=ent)
    adv = np.array([1.0, -1.0])
    expect = -np.mean(adv * [-1.0, -2.0]) + 0.5 * np.mean(adv ** 2) - 0.1 * 0.5
    np.testing.assert_allclose(loss.item(), expect, rtol=1e-6)
    loss.backward()
    np.testing.assert_allclose(v.grad.numpy(), 0.5 * 2 * (v.detach() - G).numpy() / 2)


def test_ppo_clip_loss_at_ratio_one_is_the_policy_gradient_loss():
    rng = np.random.default_rng(5)
    lp = torch.tensor(rng.normal(size=8), requires_grad=True)
    adv = torch.tensor(rng.normal(size=8))
    loss = ac.ppo_clip_loss(lp, lp.detach().clone(), adv, clip=0.2)
    loss.backward()
    np.testing.assert_allclose(loss.item(), -adv.mean().item())
    np.testing.assert_allclose(lp.grad.numpy(), -adv.numpy() / 8)   # -A grad log pi / B


@pytest.mark.parametrize("seed", range(4))
def test_ppo_clip_loss_properties(seed):
    rng = np.random.default_rng(seed)
    old = torch.tensor(rng.normal(size=50))
    lp = (old + torch.tensor(rng.normal(scale=0.4, size=50))).requires_grad_(True)
    adv = torch.tensor(rng.normal(size=50))
    eps = 0.2
    loss = ac.ppo_clip_loss(lp, old, adv, clip=eps)
    loss.backward()
    ratio = torch.exp(lp.detach() - old)
    assert loss.item() >= -(ratio * adv).mean().item() - 1e-12      # L_clip <= L_unclipped
    clipped = ((ratio > 1 + eps) & (adv > 0)) | ((ratio < 1 - eps) & (adv < 0))
    assert clipped.any() and (~clipped).any()
    np.testing.assert_allclose(lp.grad[clipped].numpy(), 0.0)
    np.testing.assert_allclose(lp.grad[~clipped].numpy(),
                               -(ratio * adv)[~clipped].numpy() / 50, rtol=1e-10)


def test_ppo_clip_loss_finite_differences():
    rng = np.random.default_rng(9)
    old = torch.tensor(rng.normal(size=5))
    lp0 = old + torch.tensor([0.05, -0.05, 0.3, -0.3, 0.0], dtype=torch.float64)
    adv = torch.tensor([1.0, -1.0, -1.0, 1.0, 2.0], dtype=torch.float64)
    lp = lp0.clone().requires_grad_(True)
    ac.ppo_clip_loss(lp, old, adv).backward()
    h = 1e-6
    fd = [(ac.ppo_clip_loss(lp0 + h * e, old, adv) - ac.ppo_clip_loss(lp0 - h * e, old, adv))
          .item() / (2 * h) for e in torch.eye(5, dtype=torch.float64)]
    np.testing.assert_allclose(lp.grad.numpy(), fd, atol=1e-8)


def test_value_loss_clipping():
    v = torch.tensor([0.0, 1.0, 3.0], requires_grad=True)
    G, old = torch.tensor([1.0, 1.0, 0.0]), torch.tensor([0.0, 0.0, 0.0])
    np.testing.assert_allclose(ac.value_loss(v, G).item(), (1 + 0 + 9) / 3)
    clipped = ac.value_loss(v, G, old, clip=0.5)
    # per sample: max((G - V)^2, (G - old - clip(V - old))^2) = max(1, 1), max(0, .25), max(9, .25)
    np.testing.assert_allclose(clipped.item(), (1 + 0.25 + 9) / 3)


def test_sac_targets_min_and_entropy_sign():
    y = ac.sac_targets([1.0, 1.0, 1.0], [2.0, 5.0, 5.0], [3.0, 4.0, 4.0], [-1.0, -1.0, 0.5],
                       [0.0, 1.0, 0.0], gamma=0.5, alpha=0.2)
    np.testing.assert_allclose(y.numpy(), [1 + 0.5 * (2 + 0.2), 1.0, 1 + 0.5 * (4 - 0.1)],
                               rtol=1e-6)
    assert not y.requires_grad


def test_squashed_gaussian_log_prob_is_the_change_of_variables():
    g = torch.Generator().manual_seed(0)
    actor = ac.SquashedGaussianActor(3, 1, [-2.0], [2.0], 16, generator=g)
    x = torch.randn(6, 3, generator=g)
    noise = torch.randn(6, 1, generator=g)
    a, logp = actor.sample(x, noise)
    mu, log_std = actor._mu_log_std(x)
    u = mu + log_std.exp() * noise
    ref = (torch.distributions.Normal(mu, log_std.exp()).log_prob(u)
           - torch.log(2.0 * (1 - torch.tanh(u) ** 2))).sum(-1)
    np.testing.assert_allclose(logp.detach().numpy(), ref.detach().numpy(), rtol=1e-4, atol=1e-4)
    assert torch.all(a.abs() <= 2.0)


def test_mlp_is_seeded_and_orthogonal():
    a = ac.MLP(4, 2, 8, generator=torch.Generator().manual_seed(3))
    b = ac.MLP(4, 2, 8, generator=torch.Generator().manual_seed(3))
    for p, q in zip(a.parameters(), b.parameters(), strict=True):
        assert torch.equal(p, q)
    W = a.net[2].weight.detach()
    np.testing.assert_allclose((W @ W.T).numpy(), 2.0 * np.eye(8), atol=1e-5)


# -- learners (seeded smoke checks, tiny budgets) --------------------------------------------
def _same_history(f):
    h1, h2 = f().history, f().history
    np.testing.assert_array_equal(h1, h2)
    return h1


def test_ppo_learns_a_little_on_cartpole_and_is_reproducible():
    def run():
        return ac.ppo(gym.make("CartPole-v1"), n_steps=8 * 32 * 24, rng=np.random.default_rng(0),
                      anneal_lr=False, anneal_clip=False)
    h = _same_history(run)
    # seed 0 (measured: 19 -> 94): the mean episode length grows from ~20 (random) in 6,144 steps
    assert h["return"][:20].mean() < 40
    assert h["return"][-10:].mean() > 60
    assert set(h.dtype.names) == {"return", "length", "terminated", "step"}


def test_ppo_rejects_continuous_actions_and_bad_rng():
    with pytest.raises(TypeError, match="Discrete"):
        ac.ppo(gym.make("Pendulum-v1"), n_steps=10, rng=np.random.default_rng(0))
    with pytest.raises(TypeError):
        ac.ppo(gym.make("CartPole-v1"), n_steps=10, rng=0)


def test_episode_learners_and_a2c_run_reproducibly():
    env = gym.make("CartPole-v1")
    for f in (lambda: ac.one_step_actor_critic(env, n_episodes=5, rng=np.random.default_rng(1)),
              lambda: ac.reinforce_with_critic(env, n_episodes=8, rng=np.random.default_rng(1)),
              lambda: ac.a2c(env, n_steps=400, rng=np.random.default_rng(1))):
        h = _same_history(f)
        assert len(h) > 0 and np.all(h["length"] > 0)


def test_sac_runs_on_pendulum_and_adapts_alpha():
    def run():
        return ac.sac(gym.make("Pendulum-v1"), n_steps=300, rng=np.random.default_rng(0),
                      hidden=32, batch_size=32, learning_starts=100)
    t1, t2 = run(), run()
    np.testing.assert_array_equal(t1.losses, t2.losses)
    assert len(t1.history) == 1 and t1.history["length"][0] == 200     # truncated at 200
    assert not t1.history["terminated"][0]
    alpha = t1.info["alpha"]
    assert alpha[0] == 1.0 and alpha[-1] < 1.0            # the temperature moves
    a = t1.act(np.zeros(3, dtype=np.float32))
    assert a.shape == (1,) and -2.0 <= a[0] <= 2.0


def test_twin_q_is_two_mlps_drawn_from_the_same_generator():
    # SAC's critics: one module evaluating both by batched products, initialised as two
    # separate MLPs would be (same generator, one after the other); values and gradients agree
    from rl101._deep import MLP

    twin = ac.TwinQ(5, 16, generator=torch.Generator().manual_seed(3))
    g = torch.Generator().manual_seed(3)
    mlps = [MLP(5, 1, 16, activation="relu", orthogonal=False, generator=g) for _ in range(2)]
    x = torch.randn(7, 5, generator=torch.Generator().manual_seed(0), requires_grad=True)
    q = twin(x)
    assert q.shape == (2, 7) and len(twin) == 2
    ref = torch.stack([m(x)[:, 0] for m in mlps])
    torch.testing.assert_close(q, ref, atol=1e-6, rtol=1e-6)
    for critic, m in zip(twin, mlps, strict=True):        # one critic at a time, (B, 1)
        torch.testing.assert_close(critic(x), m(x), atol=1e-6, rtol=1e-6)
    # the gradient of a loss on both critics: the same for the input and the weights
    gx = torch.autograd.grad((q[0] - 2 * q[1]).pow(2).sum(), x, retain_graph=True)[0]
    gx_ref = torch.autograd.grad((ref[0] - 2 * ref[1]).pow(2).sum(), x,
                                 retain_graph=True)[0]
    torch.testing.assert_close(gx, gx_ref, atol=1e-5, rtol=1e-5)
    (q[0] - 2 * q[1]).pow(2).sum().backward()
    (ref[0] - 2 * ref[1]).pow(2).sum().backward()
    first = [m.net[0] for m in mlps]
    torch.testing.assert_close(twin.weight[0].grad,
                               torch.stack([lin.weight.grad.T for lin in first]),
                               atol=1e-5, rtol=1e-5)
    assert sum(p.numel() for p in twin.parameters()) == sum(
        p.numel() for m in mlps for p in m.parameters())
