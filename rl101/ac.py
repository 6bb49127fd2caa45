r"""Actor-critic methods: TD errors, n-step returns, GAE, A2C, PPO and SAC, in PyTorch on the CPU.

An **actor** (a policy :math:`\pi_\theta(a \mid x)` that acts) and a **critic** (a value
function :math:`V_w(x)` that assesses the actions taken by the actor) -- the SCOOL deck's two
agents. The pieces, each a small unit that the tests and the exercises check on its own:

* :func:`td_errors`, :func:`n_step_returns`, :func:`gae` -- the critic's targets and the
  advantages, over a rollout with episode boundaries (pure numpy);
* :func:`actor_critic_loss` -- :math:`-\hat A \log\pi + c\,(G - V)^2 - \beta H` with the
  advantage detached (no gradient from the actor's term into the critic);
* :func:`ppo_clip_loss`, :func:`value_loss` -- PPO's clipped surrogate and the (optionally
  clipped) value loss (Schulman et al., 2017; ``value_loss`` is :func:`rl101._deep.value_loss`,
  the one critic loss of the deep modules, also ``pg.value_loss``);
* :func:`sac_targets` -- the soft Bellman target :math:`r + \gamma(1-d)(\min_i Q_i - \alpha
  \log\pi)` (Haarnoja et al., 2018);
* learners returning :class:`Trained`: :func:`one_step_actor_critic` (Sutton & Barto, section
  13.5: the critic bootstraps), :func:`reinforce_with_critic` (the SCOOL deck's pseudo-code:
  a learned baseline, nothing bootstraps), :func:`a2c`, :func:`ppo` (discrete actions,
  several copies of the environment stepped in lock-step) and :func:`sac` (continuous
  actions, a squashed Gaussian policy).

Rollout arrays have time as their first axis, shape ``(T,)`` or ``(T, N)`` for ``N`` copies of
the environment. ``reward[t]`` is :math:`r_t`, received after :math:`a_t`;
``value[t]`` is :math:`V(x_t)`; ``next_value[t]`` is :math:`V(x_{t+1})` **of the observation
the step returned** (for a step that ended an episode, the final observation, not the first
one of the next episode); ``terminated[t]``: :math:`x_{t+1}` is terminal (no bootstrap);
``done[t]``: the episode ended at step ``t`` (terminated **or** truncated): sums of future
rewards stop there (``done`` must be 1 wherever ``terminated`` is; it is not checked, so
that a wrong mask can be computed on purpose). A truncated step (a time limit, CartPole's 500) bootstraps from
``next_value``; a terminated one does not.

Conventions (the design notes' deep-RL rules): CPU, small networks, one torch thread while
training; every random number comes from ``rng`` (networks built from a ``torch.Generator``
seeded with ``rng.integers(2**63)``, actions sampled with ``rng``, minibatches from
``rng.permutation``). Shared with chapter 8 (:mod:`rl101.dqn`): the thread guard, the seeded
generator, :func:`~rl101.dqn.polyak_update`, :func:`~rl101.dqn.evaluate` and the history
layout.

References: Sutton & Barto (2018), sections 7.1 (n-step returns), 12.1 (the lambda-return),
13.4-13.5 (baselines, actor-critic); Mnih et al. (2016) (A3C/A2C); Schulman et al. (2016)
(GAE), (2017) (PPO); Haarnoja et al. (2018) (SAC); Lillicrap et al. (2016) (DDPG); Huang et
al. (2022), "The 37 implementation details of PPO"; Raffin et al. (2021) (Stable-Baselines3
and the RL Zoo).
"""

from __future__ import annotations

import copy
import time
from collections.abc import Callable
from typing import Any, NamedTuple

import gymnasium as gym
import numpy as np
import torch
from torch import nn

from rl101 import _checks
from rl101._deep import sample_categorical, value_loss
from rl101.dqn import (
    HISTORY_DTYPE,
    check_env,
    check_non_negative_int,
    evaluate,
    observation_encoder,
    polyak_update,
    torch_generator,
    torch_threads,
)

__all__ = [
    "HISTORY_DTYPE",
    "MLP",
    "SquashedGaussianActor",
    "Trained",
    "a2c",
    "actor_critic_loss",
    "evaluate",
    "gae",
    "n_step_returns",
    "one_step_actor_critic",
    "ppo",
    "ppo_clip_loss",
    "reinforce_with_critic",
    "sac",
    "sac_targets",
    "td_errors",
    "value_loss",
]


# -------------------------------------------------------------------------------------------
# targets and advantages (pure numpy)
# -------------------------------------------------------------------------------------------
def _rollout(*arrays, names):
    out = [np.asarray(a, dtype=float) for a in arrays]
    shape = out[0].shape
    if out[0].ndim == 0:
        raise ValueError(f"{names[0]} must have a time axis, shape (T,) or (T, N); got a scalar")
    for a, n in zip(out, names, strict=True):
        if a.shape != shape:
            raise ValueError(f"{n} has shape {a.shape}; expected {shape} like {names[0]}")
        if not np.all(np.isfinite(a)):
            raise ValueError(f"{n} contains NaN or infinite values")
    return out


def td_errors(reward, value, next_value, terminated, *, gamma: float) -> np.ndarray:
    r"""The one-step TD errors of a rollout:

    .. math:: \delta_t = r_t + \gamma\,(1 - d_t)\, V(x_{t+1}) - V(x_t)

    with :math:`d_t` = ``terminated[t]``: a terminal :math:`x_{t+1}` is worth 0 (no
    bootstrap); a truncated step (``terminated = 0``) bootstraps from ``next_value[t]``.
    :math:`\delta_t` estimates the advantage :math:`A(x_t, a_t) = Q(x_t, a_t) - V(x_t)`
    (Sutton & Barto, section 13.5). Shapes: all (T,) or (T, N) -> same.
    """
    gamma = _checks.check_unit(gamma, "gamma")
    r, v, nv, d = _rollout(reward, value, next_value, terminated,
                           names=("reward", "value", "next_value", "terminated"))
    return r + gamma * (1.0 - d) * nv - v


def n_step_returns(reward, next_value, terminated, done, *, gamma: float,
                   n: int | None) -> np.ndarray:
    r"""The n-step returns of a rollout (Sutton & Barto, section 7.1):

    .. math:: \zeta_t^{(n)} = \sum_{k=0}^{m-1} \gamma^k r_{t+k}
              + \gamma^{m} (1 - d_{t+m-1})\, V(x_{t+m})

    where :math:`m \le n` stops early at the end of the episode (``done``) or of the rollout;
    the bootstrap :math:`V(x_{t+m})` is ``next_value[t+m-1]``, dropped when that step
    ``terminated`` (kept when it was truncated or when the rollout simply ended).
    ``n=None`` is :math:`n = \infty`: the Monte Carlo return to the end of the episode (still
    bootstrapped at a truncation or at the end of the rollout). ``n=1`` is
    :math:`r_t + \gamma (1-d_t) V(x_{t+1})`. Shapes: all (T,) or (T, N) -> same.
    """
    gamma = _checks.check_unit(gamma, "gamma")
    r, nv, term, dn = _rollout(reward, next_value, terminated, done,
                               names=("reward", "next_value", "terminated", "done"))
    T = r.shape[0]
    n = T if n is None else _checks.check_positive_int(n, "n")
    G = np.zeros_like(r)
    for t in range(T):
        acc = np.zeros(r.shape[1:])
        disc = np.ones(r.shape[1:])
        alive = np.ones(r.shape[1:], dtype=bool)     # this column's sum is still running
        for k in range(min(n, T - t)):
            j = t + k
            acc = acc + alive * disc * r[j]
            last = alive & ((dn[j] > 0) | (k == n - 1) | (j == T - 1))
            # the sum stops at j: bootstrap from V(x_{j+1}) unless x_{j+1} is terminal
            acc = acc + last * disc * gamma * (1.0 - term[j]) * nv[j]
            alive = alive & ~last
            disc = disc * gamma
        G[t] = acc
    return G


def gae(reward, value, next_value, terminated, done, *, gamma: float,
        lam: float) -> np.ndarray:
    r"""Generalized advantage estimation (Schulman et al., 2016), over a rollout:

    .. math:: \hat A_t = \sum_{k \ge 0} (\gamma\lambda)^k \delta_{t+k}, \qquad
              \hat A_t = \delta_t + \gamma\lambda\, (1 - \mathrm{done}_t)\, \hat A_{t+1}

    with :math:`\delta_t` from :func:`td_errors` and the sum cut at the end of each episode
    (``done``: terminated or truncated) and at the end of the rollout. :math:`\lambda = 0`
    gives :math:`\delta_t` (one-step, low variance, biased by :math:`V`); :math:`\lambda = 1`
    gives :math:`\zeta_t - V(x_t)` with :math:`\zeta_t` the Monte Carlo return (unbiased, high
    variance); in general :math:`\hat A_t + V(x_t)` is the :math:`\lambda`-return
    :math:`\zeta_t^\lambda = (1-\lambda)\sum_n \lambda^{n-1} \zeta_t^{(n)}` of chapter 6 (Sutton &
    Barto, section 12.1), the critic's target in PPO. A truncated last step bootstraps
    through :math:`\delta_t`; a terminated one does not.

    Spinning Up's ``finish_path`` computes the same with ``scipy.signal.lfilter``; this is
    the loop written out. Shapes: all (T,) or (T, N) -> (T,) or (T, N).
    """
    lam = _checks.check_unit(lam, "lam")
    delta = td_errors(reward, value, next_value, terminated, gamma=gamma)
    (dn,) = _rollout(done, names=("done",))
    if dn.shape != delta.shape:
        raise ValueError(f"done has shape {dn.shape}; expected {delta.shape} like reward")
    gamma = float(gamma)
    adv = np.zeros_like(delta)
    running = np.zeros(delta.shape[1:])
    # the next lines are GAE-lambda: accumulate backwards, and forget at episode boundaries
    for t in reversed(range(delta.shape[0])):
        running = delta[t] + gamma * lam * (1.0 - dn[t]) * running
        adv[t] = running
    return adv


# -------------------------------------------------------------------------------------------
# losses (torch)
# -------------------------------------------------------------------------------------------
def _t(x, like: torch.Tensor | None = None) -> torch.Tensor:
    dtype = like.dtype if like is not None else torch.float32
    if isinstance(x, torch.Tensor):
        return x.to(dtype)
    return torch.as_tensor(np.asarray(x), dtype=dtype)


def actor_critic_loss(log_prob: torch.Tensor, value: torch.Tensor, target, *,
                      value_coef: float = 0.5, beta: float = 0.0,
                      entropy: torch.Tensor | None = None) -> torch.Tensor:
    r"""The actor-critic loss of a batch, a scalar tensor:

    .. math:: L(\theta, w) = -\frac1B \sum_j \hat A_j \log\pi_\theta(a_j \mid x_j)
              + c\, \frac1B \sum_j \bigl(G_j - V_w(x_j)\bigr)^2
              - \beta\, \frac1B \sum_j H\bigl(\pi_\theta(\cdot \mid x_j)\bigr),
              \qquad \hat A_j = G_j - V_w(x_j)

    The SCOOL deck's :math:`\mathcal L_{AC}(\theta) = -(Q - V)\log\pi^\theta` for the actor,
    plus the critic's squared error. The advantage multiplies :math:`\nabla\log\pi` as a
    **number**: it is detached, so that the actor's term sends no gradient into the critic
    (otherwise the critic would learn to make :math:`V` large where :math:`\log\pi` is
    large, not to predict returns). ``target`` :math:`G_j` (an n-step or :math:`\lambda`
    return) is a constant. The entropy bonus is **subtracted** from the loss (the objective
    adds :math:`+\beta H`: more entropy, more exploration). Shapes: ``log_prob``, ``value``,
    ``target``, ``entropy`` (B,) -> scalar.
    """
    if log_prob.shape != value.shape:
        raise ValueError(f"log_prob {tuple(log_prob.shape)} and value {tuple(value.shape)} "
                         "must have the same shape (B,)")
    target = _t(target, value).detach()
    if target.shape != value.shape:
        raise ValueError(f"target {tuple(target.shape)} must have the shape of value "
                         f"{tuple(value.shape)}")
    advantage = (target - value).detach()          # a number for the actor, no graph
    loss = -(advantage * log_prob).mean() + value_coef * (target - value).pow(2).mean()
    if entropy is not None and beta:
        loss = loss - beta * entropy.mean()
    return loss


def ppo_clip_loss(log_prob: torch.Tensor, old_log_prob, advantage, *,
                  clip: float = 0.2) -> torch.Tensor:
    r"""PPO's clipped surrogate, as a loss to minimise (Schulman et al., 2017, eq. 7):

    .. math:: L(\theta) = -\frac1B \sum_j \min\bigl(\rho_j \hat A_j,\
              \mathrm{clip}(\rho_j, 1 - \epsilon, 1 + \epsilon)\, \hat A_j\bigr),
              \qquad \rho_j = \frac{\pi_\theta(a_j \mid x_j)}{\pi_{\theta_\text{old}}(a_j
              \mid x_j)} = e^{\log\pi_\theta - \log\pi_{\theta_\text{old}}}

    The Aguzzi deck's "surrogate objective function to avoid too large policy updates": once
    the ratio has moved by more than :math:`\epsilon` in the direction the advantage favours
    (:math:`\rho > 1 + \epsilon` with :math:`\hat A > 0`, :math:`\rho < 1 - \epsilon` with
    :math:`\hat A < 0`), the term is constant and its gradient is zero; in the other
    direction it is not clipped (the min keeps the pessimistic value). Properties: at
    :math:`\rho = 1` its value and gradient are those of the policy-gradient loss
    :math:`-\hat A\,\rho` (whose gradient is :math:`-\hat A \nabla\log\pi`); the clipped
    objective is never above the unclipped one, so this loss is never below
    :math:`-\frac1B\sum_j \rho_j \hat A_j`. ``old_log_prob`` and ``advantage`` are constants
    (detached). Shapes: (B,) each -> scalar.
    """
    clip = _checks.check_unit(clip, "clip")
    old = _t(old_log_prob, log_prob).detach()
    adv = _t(advantage, log_prob).detach()
    if old.shape != log_prob.shape or adv.shape != log_prob.shape:
        raise ValueError(f"log_prob {tuple(log_prob.shape)}, old_log_prob {tuple(old.shape)} "
                         f"and advantage {tuple(adv.shape)} must have the same shape (B,)")
    ratio = torch.exp(log_prob - old)
    unclipped = ratio * adv
    clipped = torch.clamp(ratio, 1.0 - clip, 1.0 + clip) * adv
    return -torch.min(unclipped, clipped).mean()


def sac_targets(reward, next_q1, next_q2, next_log_prob, terminated, *, gamma: float,
                alpha: float) -> torch.Tensor:
    r"""SAC's soft Bellman targets (Haarnoja et al., 2018; clipped double Q of Fujimoto et
    al., 2018):

    .. math:: y = r + \gamma (1 - d)\Bigl(\min_{i=1,2} Q_{w_i^-}(x', a')
              - \beta \log \pi_\theta(a' \mid x')\Bigr), \qquad a' \sim \pi_\theta(\cdot
              \mid x')

    The minimum of the two target critics fights the overestimation that a max (or an
    actor climbing one critic) causes; :math:`-\beta\log\pi` (:math:`\beta` the temperature,
    the argument ``alpha``) is an entropy **bonus**
    (rare actions, large :math:`-\log\pi`, raise the target). A truncated step has
    ``terminated = 0`` and bootstraps. Shapes: all (B,) -> (B,); returned without graph.
    """
    gamma = _checks.check_unit(gamma, "gamma")
    with torch.no_grad():
        q1 = _t(next_q1)
        r, q2, lp, d = (_t(x, q1) for x in (reward, next_q2, next_log_prob, terminated))
        return r + gamma * (1.0 - d) * (torch.min(q1, q2) - float(alpha) * lp)


# -------------------------------------------------------------------------------------------
# networks
# -------------------------------------------------------------------------------------------
class MLP(nn.Module):
    r"""An MLP ``in_dim -> hidden -> hidden -> out_dim`` (two hidden layers, ``tanh`` or
    ``relu``), initialised from ``generator``.

    ``orthogonal=True``: orthogonal weights with gain :math:`\sqrt 2` in the hidden layers and
    ``out_gain`` in the last one, zero biases (the PPO implementations' detail: 0.01 for the
    policy's logits, so that the first policy is near uniform; 1 for the value);
    ``orthogonal=False``: PyTorch's default uniform :math:`\pm 1/\sqrt{\text{fan-in}}`, drawn
    from ``generator`` (as :class:`rl101.dqn.QNetwork`).
    """

    def __init__(self, in_dim: int, out_dim: int, hidden: int = 64, *, activation: str = "tanh",
                 orthogonal: bool = True, out_gain: float = 1.0,
                 generator: torch.Generator | None = None) -> None:
        super().__init__()
        for name, v in (("in_dim", in_dim), ("out_dim", out_dim), ("hidden", hidden)):
            _checks.check_positive_int(v, name)
        act = {"tanh": nn.Tanh, "relu": nn.ReLU}[_checks.check_kind(activation, ("tanh", "relu"),
                                                                    "activation")]
        with torch.random.fork_rng(devices=[]):
            self.net = nn.Sequential(nn.Linear(in_dim, hidden), act(),
                                     nn.Linear(hidden, hidden), act(),
                                     nn.Linear(hidden, out_dim))
        layers = [m for m in self.net if isinstance(m, nn.Linear)]
        with torch.no_grad():
            for i, layer in enumerate(layers):
                if orthogonal:
                    gain = out_gain if i == len(layers) - 1 else float(np.sqrt(2.0))
                    nn.init.orthogonal_(layer.weight, gain=gain, generator=generator)
                    layer.bias.zero_()
                else:
                    bound = 1.0 / float(np.sqrt(layer.in_features))
                    for p in (layer.weight, layer.bias):
                        p.copy_(torch.rand(p.shape, generator=generator) * (2 * bound) - bound)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """(..., in_dim) -> (..., out_dim)."""
        return self.net(x)


def _categorical(logits: torch.Tensor, action: torch.Tensor):
    """log pi(a | x) (B,) and the entropy (B,) of softmax(logits) (B, A)."""
    logp_all = torch.log_softmax(logits, dim=-1)
    logp = logp_all.gather(-1, action.long().unsqueeze(-1)).squeeze(-1)
    entropy = -(logp_all.exp() * logp_all).sum(-1)
    return logp, entropy


class SquashedGaussianActor(nn.Module):
    r"""SAC's policy: :math:`a = \text{low} + (\tanh u + 1)\,(\text{high} - \text{low})/2`,
    :math:`u \sim \mathcal N(\mu_\theta(x), \sigma_\theta(x)^2)` (diagonal), with

    .. math:: \log\pi(a \mid x) = \log\mathcal N(u; \mu, \sigma^2)
              - \sum_i \log\bigl(1 - \tanh^2 u_i\bigr) - \sum_i \log\text{scale}_i

    (Haarnoja et al., 2018, appendix C). :meth:`sample` is reparameterised
    (:math:`u = \mu + \sigma\varepsilon`, the noise given), so gradients flow through the
    action into the critic's value; :meth:`greedy` is the squashed mean.
    """

    def __init__(self, obs_dim: int, act_dim: int, low, high, hidden: int = 256, *,
                 generator: torch.Generator | None = None) -> None:
        super().__init__()
        self.body = MLP(obs_dim, 2 * act_dim, hidden, activation="relu", orthogonal=False,
                        generator=generator)
        self.act_dim = int(act_dim)
        low, high = (np.broadcast_to(np.asarray(b, dtype=np.float32), (act_dim,)) for b in (low, high))
        self.register_buffer("center", torch.as_tensor((high + low) / 2))
        self.register_buffer("scale", torch.as_tensor((high - low) / 2))

    def _mu_log_std(self, x):
        mu, log_std = self.body(x).split(self.act_dim, dim=-1)
        return mu, torch.clamp(log_std, -20.0, 2.0)

    def sample(self, x: torch.Tensor, noise: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """(B, obs_dim), noise (B, act_dim) -> action (B, act_dim), log pi (B,)."""
        mu, log_std = self._mu_log_std(x)
        std = log_std.exp()
        u = mu + std * noise
        logp = (-0.5 * noise.pow(2) - log_std - 0.5 * np.log(2 * np.pi)).sum(-1)
        # log(1 - tanh(u)^2), written stably as 2 (log 2 - u - softplus(-2u))
        logp = logp - (2.0 * (np.log(2.0) - u - nn.functional.softplus(-2.0 * u))).sum(-1)
        logp = logp - torch.log(self.scale).sum()
        return self.center + self.scale * torch.tanh(u), logp

    def greedy(self, x: torch.Tensor) -> torch.Tensor:
        mu, _ = self._mu_log_std(x)
        return self.center + self.scale * torch.tanh(mu)


# -------------------------------------------------------------------------------------------
# the result
# -------------------------------------------------------------------------------------------
class Trained(NamedTuple):
    """What the learners of this module return.

    ``actor``: the policy network (logits for discrete actions; a
    :class:`SquashedGaussianActor` for :func:`sac`); ``critic``: the value network
    (:math:`V`; for :func:`sac` a ``ModuleList`` of the two Q-networks); ``history``:
    structured ndarray (n_episodes,) with fields ``return``, ``length``, ``terminated``,
    ``step`` (as :data:`rl101.dqn.HISTORY_DTYPE`); ``losses``: (n_updates,) the loss of each
    gradient step; ``encode``: obs -> float32 vector; ``info``: a dict (``steps``,
    ``updates``, ``seconds``, ``evaluations`` as (step, value) pairs, and per-algorithm
    entries).
    """

    actor: nn.Module
    critic: nn.Module
    history: np.ndarray
    losses: np.ndarray
    encode: Callable[[Any], np.ndarray]
    info: dict

    def act(self, obs):
        """The greedy action: ``argmax`` of the logits (an int) for discrete actions, the
        squashed mean (a float32 array) for :func:`sac`."""
        x = torch.as_tensor(self.encode(obs)).unsqueeze(0)
        with torch.no_grad():
            if isinstance(self.actor, SquashedGaussianActor):
                return self.actor.greedy(x)[0].numpy()
            return int(self.actor(x)[0].argmax())

    def probs(self, obs) -> np.ndarray:
        """pi(. | x) (A,) for discrete actions, float64."""
        x = torch.as_tensor(self.encode(obs)).unsqueeze(0)
        with torch.no_grad():
            return torch.softmax(self.actor(x)[0].double(), -1).numpy()

    def value(self, obs) -> float:
        """V(x) for the on-policy learners."""
        x = torch.as_tensor(self.encode(obs)).unsqueeze(0)
        with torch.no_grad():
            return float(self.critic(x)[0, 0])


def _check_env(env, who, discrete=True):
    check_env(env, who, discrete=discrete)


def _progress(it, progress, desc):
    if not progress:
        return it
    from tqdm.auto import tqdm
    return tqdm(it, desc=desc, leave=False)


# -------------------------------------------------------------------------------------------
# episode-by-episode learners: the one-step actor-critic and the SCOOL deck's loop
# -------------------------------------------------------------------------------------------
def _episode_learner(bootstrap, who, env, *, n_episodes, rng, gamma, lr_actor, lr_critic,
                     hidden, episodes_per_update, critic_epochs, discount_actor, threads,
                     max_steps):
    rng = _checks.check_rng(rng, who)
    _check_env(env, who)
    n_episodes = _checks.check_positive_int(n_episodes, "n_episodes", who)
    gamma = _checks.check_unit(gamma, "gamma", who)
    K = _checks.check_positive_int(episodes_per_update, "episodes_per_update", who)
    critic_epochs = _checks.check_positive_int(critic_epochs, "critic_epochs", who)
    max_steps = _checks.check_positive_int(max_steps, "max_steps", who)
    _checks.check_positive(lr_actor, "lr_actor", who)
    _checks.check_positive(lr_critic, "lr_critic", who)
    encode, obs_dim = observation_encoder(env.observation_space)
    n_actions = int(env.action_space.n)
    with torch_threads(threads):
        g = torch_generator(rng)
        actor = MLP(obs_dim, n_actions, hidden, out_gain=0.01, generator=g)
        critic = MLP(obs_dim, 1, hidden, generator=g)
        opt_a = torch.optim.Adam(actor.parameters(), lr=lr_actor)
        opt_c = torch.optim.Adam(critic.parameters(), lr=lr_critic)
        history, losses, batch = [], [], []
        start, step = time.perf_counter(), 0
        obs, _ = env.reset(seed=int(rng.integers(2**31)))
        for _ in _progress(range(n_episodes), False, who):
            xs, acts, rews, nxs, terms = [], [], [], [], []
            x, I, ret, term, trunc, length = encode(obs), 1.0, 0.0, False, False, 0
            for _ in range(max_steps):
                xt = torch.from_numpy(x)
                with torch.no_grad():
                    a = int(sample_categorical(actor(xt[None]), rng)[0])
                obs, r, term, trunc, _ = env.step(a)
                x2 = encode(obs)
                step += 1
                length += 1
                ret += float(r)
                if bootstrap:
                    # S&B 13.5: delta = r + gamma V(x') - V(x); w += a_w delta grad V;
                    # theta += a_theta I delta grad log pi; I *= gamma
                    v = critic(xt[None])[0, 0]
                    with torch.no_grad():
                        v2 = 0.0 if term else float(critic(torch.from_numpy(x2)[None])[0, 0])
                    delta = float(r) + gamma * v2 - v
                    opt_c.zero_grad()
                    (0.5 * delta.pow(2)).backward()   # semi-gradient: v2 is a constant
                    opt_c.step()
                    logp, _ = _categorical(actor(xt[None]), torch.tensor([a]))
                    scale = (I if discount_actor else 1.0) * float(delta.detach())
                    opt_a.zero_grad()
                    (-scale * logp[0]).backward()
                    opt_a.step()
                    losses.append(float(delta.detach()) ** 2)
                    I *= gamma
                else:
                    xs.append(x), acts.append(a), rews.append(float(r)), nxs.append(x2)
                    terms.append(bool(term))
                x = x2
                if term or trunc:
                    break
            history.append((ret, length, bool(term), step))
            obs, _ = env.reset()
            if not bootstrap:
                batch.append((np.array(xs), np.array(acts), np.array(rews), np.array(nxs),
                              np.array(terms, dtype=float)))
                if len(batch) == K:
                    losses.append(_deck_update(batch, actor, critic, opt_a, opt_c, gamma,
                                               critic_epochs, discount_actor))
                    batch = []
        info = {"steps": step, "updates": len(losses), "evaluations": [],
                "seconds": time.perf_counter() - start, "bootstrap": bootstrap}
        return Trained(actor, critic, np.array(history, dtype=HISTORY_DTYPE), np.array(losses),
                       encode, info)


def _deck_update(batch, actor, critic, opt_a, opt_c, gamma, critic_epochs, discount_actor):
    """The SCOOL deck's update on K episodes: fit V by TD, then the REINFORCE step with the
    baseline V (Q-hat is the Monte Carlo return: no bootstrap in the actor's update)."""
    X = torch.from_numpy(np.concatenate([b[0] for b in batch]))
    X2 = torch.from_numpy(np.concatenate([b[3] for b in batch]))
    R = torch.from_numpy(np.concatenate([b[2] for b in batch])).float()
    D = torch.from_numpy(np.concatenate([b[4] for b in batch])).float()
    # "update theta_V by minimizing the MSE of the TD on T"
    for _ in range(critic_epochs):
        with torch.no_grad():
            y = R + gamma * (1.0 - D) * critic(X2)[:, 0]
        opt_c.zero_grad()
        loss_c = (y - critic(X)[:, 0]).pow(2).mean()
        loss_c.backward()
        opt_c.step()
    # the actor: theta += alpha gamma^t (Q-hat_{k,t} - V-hat_{k,t}) grad log pi
    terms = []
    for xs, acts, rews, _, _ in batch:
        T = len(rews)
        G = np.zeros(T)
        acc = 0.0
        for t in reversed(range(T)):       # returns-to-go, accumulated backwards
            acc = rews[t] + gamma * acc
            G[t] = acc
        xt = torch.from_numpy(xs)
        with torch.no_grad():
            adv = torch.from_numpy(G).float() - critic(xt)[:, 0]
        disc = torch.from_numpy(gamma ** np.arange(T) if discount_actor else np.ones(T)).float()
        logp, _ = _categorical(actor(xt), torch.from_numpy(acts))
        terms.append(-(disc * adv * logp).sum())
    opt_a.zero_grad()
    loss_a = torch.stack(terms).sum() / len(batch)
    loss_a.backward()
    opt_a.step()
    return float(loss_a.detach())


def one_step_actor_critic(env: gym.Env, *, n_episodes: int, rng: np.random.Generator,
                          gamma: float = 0.99, lr_actor: float = 1e-3, lr_critic: float = 5e-3,
                          hidden: int = 64, discount_actor: bool = False,
                          threads: int | None = 1, max_steps: int = 100_000) -> Trained:
    r"""The one-step actor-critic (Sutton & Barto, section 13.5), online, one update per step:

    .. math:: \delta = r + \gamma (1 - d)\, V_w(x') - V_w(x), \qquad
              w \leftarrow w + \alpha_w\, \delta\, \nabla_w V_w(x), \qquad
              \theta \leftarrow \theta + \alpha_\theta\, I\, \delta\, \nabla_\theta
              \log\pi_\theta(a \mid x)

    with :math:`I = \gamma^t` when ``discount_actor`` (the book's pseudo-code; the usual
    implementations drop it, the default here). The critic **bootstraps**: :math:`\delta`
    uses :math:`V(x')`, so the update needs no complete episode. Adam replaces the plain
    steps. Policy: a softmax over an MLP's logits; critic: an MLP. Returns :class:`Trained`.
    """
    return _episode_learner(True, "one_step_actor_critic", env, n_episodes=n_episodes, rng=rng,
                            gamma=gamma, lr_actor=lr_actor, lr_critic=lr_critic, hidden=hidden,
                            episodes_per_update=1, critic_epochs=1,
                            discount_actor=discount_actor, threads=threads, max_steps=max_steps)


def reinforce_with_critic(env: gym.Env, *, n_episodes: int, rng: np.random.Generator,
                          gamma: float = 0.99, lr_actor: float = 1e-2, lr_critic: float = 1e-2,
                          hidden: int = 64, episodes_per_update: int = 4,
                          critic_epochs: int = 20, discount_actor: bool = False,
                          threads: int | None = 1, max_steps: int = 100_000) -> Trained:
    r"""The SCOOL deck's "actor-critic" pseudo-code, which is REINFORCE with a learned
    baseline:

    * perform K episodes and collect the transitions in :math:`\mathcal T`;
    * update :math:`\theta_V` by minimising the mean squared TD error on :math:`\mathcal T`;
    * for each episode k and step t: :math:`\hat Q_{k,t} = \sum_{j \ge t} \gamma^{j-t}
      r_{k,j}` and :math:`\theta \leftarrow \theta + \alpha \gamma^t (\hat Q_{k,t} - \hat
      V_{k,t}) \nabla_\theta \log\pi^\theta(a_{k,t} \mid x_{k,t})`.

    The critic is trained by TD, but the actor's signal :math:`\hat Q_{k,t}` is the Monte
    Carlo return: nothing the actor uses bootstraps, so it still waits for full episodes and
    keeps REINFORCE's variance (minus what the baseline removes). Sutton & Barto (section
    13.5): "REINFORCE-with-baseline ... is not considered an actor-critic method because its
    state-value function is used only as a baseline, not as a critic". ``discount_actor``
    keeps the deck's :math:`\gamma^t` (off by default, as in most implementations).
    """
    return _episode_learner(False, "reinforce_with_critic", env, n_episodes=n_episodes, rng=rng,
                            gamma=gamma, lr_actor=lr_actor, lr_critic=lr_critic, hidden=hidden,
                            episodes_per_update=episodes_per_update, critic_epochs=critic_epochs,
                            discount_actor=discount_actor, threads=threads, max_steps=max_steps)


# -------------------------------------------------------------------------------------------
# A2C and PPO: N copies of the environment in lock-step, rollouts of T steps
# -------------------------------------------------------------------------------------------
class _Rollout(NamedTuple):
    obs: np.ndarray          # (T, N, obs_dim)
    action: np.ndarray       # (T, N)
    log_prob: np.ndarray     # (T, N)
    value: np.ndarray        # (T, N)
    reward: np.ndarray       # (T, N)
    next_value: np.ndarray   # (T, N), V of the observation each step returned
    terminated: np.ndarray   # (T, N)
    done: np.ndarray         # (T, N)


class _Envs:
    """N copies of one environment stepped in lock-step, reset by hand when an episode ends
    (so that the step's own final observation is kept for the bootstrap)."""

    def __init__(self, env, n, rng, encode):
        self.envs = [env] + [copy.deepcopy(env) for _ in range(n - 1)]
        self.encode = encode
        self.obs = np.stack([encode(e.reset(seed=int(s))[0])
                             for e, s in zip(self.envs, rng.integers(2**31, size=n), strict=True)])
        self.ret = np.zeros(n)
        self.len = np.zeros(n, dtype=np.int64)

    def step(self, actions, history, step):
        n = len(self.envs)
        out = dict(next_obs=np.empty_like(self.obs), reward=np.zeros(n), term=np.zeros(n),
                   done=np.zeros(n))
        new_obs = np.empty_like(self.obs)
        for i, (e, a) in enumerate(zip(self.envs, actions, strict=True)):
            o, r, term, trunc, _ = e.step(int(a))
            x = self.encode(o)
            out["next_obs"][i], out["reward"][i], out["term"][i] = x, r, term
            self.ret[i] += float(r)
            self.len[i] += 1
            if term or trunc:
                out["done"][i] = 1.0
                history.append((self.ret[i], self.len[i], bool(term), step))
                self.ret[i], self.len[i] = 0.0, 0
                x = self.encode(e.reset()[0])
            new_obs[i] = x
        self.obs = new_obs
        return out


def _on_policy(algo, env, *, n_steps, rng, n_envs, rollout, gamma, lam, lr, anneal_lr,
               n_epochs, batch_size, clip, anneal_clip, clip_value, value_coef, beta,
               max_grad_norm, normalize_advantage, orthogonal_init, hidden,
               bootstrap_truncation, threads, progress, callback, callback_every):
    who = algo
    rng = _checks.check_rng(rng, who)
    _check_env(env, who)
    n_steps = _checks.check_positive_int(n_steps, "n_steps", who)
    N = _checks.check_positive_int(n_envs, "n_envs", who)
    T = _checks.check_positive_int(rollout, "rollout", who)
    gamma = _checks.check_unit(gamma, "gamma", who)
    lam = _checks.check_unit(lam, "lam", who)
    _checks.check_positive(lr, "lr", who)
    n_epochs = _checks.check_positive_int(n_epochs, "n_epochs", who)
    _checks.check_positive_int(callback_every, "callback_every", who)
    B = T * N
    mb = B if batch_size is None else min(_checks.check_positive_int(batch_size, "batch_size",
                                                                     who), B)
    _checks.check_callable(callback, "callback", who)
    encode, obs_dim = observation_encoder(env.observation_space)
    n_actions = int(env.action_space.n)
    n_updates = max(1, n_steps // B)

    with torch_threads(threads):
        g = torch_generator(rng)
        actor = MLP(obs_dim, n_actions, hidden, orthogonal=orthogonal_init, out_gain=0.01,
                    generator=g)
        critic = MLP(obs_dim, 1, hidden, orthogonal=orthogonal_init, out_gain=1.0, generator=g)
        params = list(actor.parameters()) + list(critic.parameters())
        optimizer = torch.optim.Adam(params, lr=lr, eps=1e-5)
        envs = _Envs(env, N, rng, encode)
        history, losses, evaluations, clip_fracs = [], [], [], []
        start = time.perf_counter()
        step = 0

        def snapshot():
            info = {"steps": step, "updates": len(losses), "evaluations": evaluations,
                    "seconds": time.perf_counter() - start, "clip_fraction": clip_fracs}
            return Trained(actor, critic, np.array(history, dtype=HISTORY_DTYPE),
                           np.array(losses), encode, info)

        next_check = callback_every
        for update in _progress(range(n_updates), progress, who):
            frac = 1.0 - update / n_updates          # 1 -> 1/n_updates: linear annealing
            for group in optimizer.param_groups:
                group["lr"] = lr * frac if anneal_lr else lr
            eps_clip = clip * frac if anneal_clip else clip

            # -- collect T steps from each of the N copies ------------------------------
            buf = {k: np.zeros((T, N)) for k in ("action", "log_prob", "value", "reward",
                                                 "terminated", "done")}
            obs_buf = np.zeros((T, N, obs_dim), dtype=np.float32)
            next_obs_buf = np.zeros((T, N, obs_dim), dtype=np.float32)
            for t in range(T):
                x = torch.from_numpy(envs.obs)
                with torch.no_grad():
                    logits = actor(x)
                    v = critic(x)[:, 0]
                a = sample_categorical(logits, rng)
                logp, _ = _categorical(logits, torch.from_numpy(a))
                obs_buf[t] = envs.obs
                step += N
                out = envs.step(a, history, step)
                buf["action"][t], buf["log_prob"][t], buf["value"][t] = a, logp.numpy(), v.numpy()
                buf["reward"][t], buf["done"][t] = out["reward"], out["done"]
                # the ablation "truncation = termination" drops the bootstrap at time limits
                buf["terminated"][t] = out["done"] if not bootstrap_truncation else out["term"]
                next_obs_buf[t] = out["next_obs"]
            with torch.no_grad():
                next_v = critic(torch.from_numpy(next_obs_buf.reshape(B, obs_dim)))[:, 0]
            next_v = next_v.numpy().reshape(T, N)
            adv = gae(buf["reward"], buf["value"], next_v, buf["terminated"], buf["done"],
                      gamma=gamma, lam=lam)
            ret = adv + buf["value"]                 # the lambda-returns: the critic's target

            # -- learn: n_epochs passes over the rollout in minibatches ----------------
            X = torch.from_numpy(obs_buf.reshape(B, obs_dim))
            A_ = torch.from_numpy(buf["action"].reshape(B)).long()
            OLD = torch.from_numpy(buf["log_prob"].reshape(B)).float()
            ADV = torch.from_numpy(adv.reshape(B)).float()
            RET = torch.from_numpy(ret.reshape(B)).float()
            V_OLD = torch.from_numpy(buf["value"].reshape(B)).float()
            for _ in range(n_epochs):
                perm = rng.permutation(B)
                for i in range(0, B, mb):
                    idx = torch.from_numpy(perm[i:i + mb])
                    logp, ent = _categorical(actor(X[idx]), A_[idx])
                    v = critic(X[idx])[:, 0]
                    adv_mb = ADV[idx]
                    if normalize_advantage and len(idx) > 1:
                        adv_mb = (adv_mb - adv_mb.mean()) / (adv_mb.std() + 1e-8)
                    if algo == "ppo":
                        pg = ppo_clip_loss(logp, OLD[idx], adv_mb, clip=eps_clip)
                        with torch.no_grad():
                            clip_fracs.append(float(((logp - OLD[idx]).exp() - 1).abs()
                                                    .gt(eps_clip).float().mean()))
                    else:
                        pg = -(adv_mb.detach() * logp).mean()
                    vl = value_loss(v, RET[idx], V_OLD[idx], clip=clip_value)
                    loss = pg + value_coef * vl - beta * ent.mean()
                    optimizer.zero_grad()
                    loss.backward()
                    if max_grad_norm is not None:
                        nn.utils.clip_grad_norm_(params, max_grad_norm)
                    optimizer.step()
                    losses.append(float(loss.detach()))
            if callback is not None and (step >= next_check or update == n_updates - 1):
                next_check += callback_every
                out = callback(step, snapshot())
                evaluations.append((step, out))
                if out is StopIteration:
                    break
        return snapshot()


def ppo(
    env: gym.Env,
    *,
    n_steps: int,
    rng: np.random.Generator,
    n_envs: int = 8,
    rollout: int = 32,
    gamma: float = 0.98,
    lam: float = 0.8,
    lr: float = 1e-3,
    anneal_lr: bool = True,
    n_epochs: int = 20,
    batch_size: int | None = 256,
    clip: float = 0.2,
    anneal_clip: bool = True,
    clip_value: float | None = None,
    value_coef: float = 0.5,
    beta: float = 0.0,
    max_grad_norm: float | None = 0.5,
    normalize_advantage: bool = True,
    orthogonal_init: bool = True,
    hidden: int = 64,
    bootstrap_truncation: bool = True,
    threads: int | None = 1,
    progress: bool = False,
    callback: Callable[[int, Trained], Any] | None = None,
    callback_every: int = 10_000,
) -> Trained:
    r"""Proximal policy optimisation with the clipped surrogate (Schulman et al., 2017).

    Repeat: run the current policy :math:`\pi_{\theta_\text{old}}` for ``rollout`` steps in
    each of ``n_envs`` copies of ``env``; compute the advantages :math:`\hat A_t` by
    :func:`gae` and the critic's targets :math:`\hat A_t + V(x_t)` (the
    :math:`\lambda`-returns); then ``n_epochs`` passes over the ``rollout * n_envs`` samples
    in shuffled minibatches, each one gradient step (Adam) on

    .. math:: L = L^\text{CLIP}(\theta) + c\, L^V(w) - \beta\, H(\pi_\theta)

    (:func:`ppo_clip_loss`, :func:`value_loss`). Several epochs reuse the data, which a plain
    policy gradient cannot (its gradient is valid only at :math:`\theta_\text{old}`); the
    clip keeps :math:`\pi_\theta` near :math:`\pi_{\theta_\text{old}}` -- "avoid too large
    policy updates" (the Aguzzi deck). PPO is on-policy (the RL 101 deck's review question
    10): each rollout is used for one round of updates, then thrown away.

    The defaults are RL Baselines3 Zoo's tuned PPO for CartPole-v1 (8 environments, 32
    steps each, minibatches of 256, 20 epochs, :math:`\gamma = 0.98`, :math:`\lambda = 0.8`,
    learning rate :math:`10^{-3}` and clip 0.2 both annealed linearly to 0, no entropy
    bonus) with Stable-Baselines3's implementation details: separate 64 x 64 ``tanh``
    networks, orthogonal initialisation, advantages normalised per minibatch, gradient norm
    clipped at 0.5, no value clipping, Adam's :math:`\epsilon = 10^{-5}`. Each detail is a
    keyword, for the chapter's ablation; ``bootstrap_truncation=False`` treats CartPole's
    time limit as a termination (the classic bug).

    Parameters
    ----------
    env : gymnasium.Env
        Discrete actions; Box or Discrete observations. The other ``n_envs - 1`` copies are
        ``copy.deepcopy(env)``; each is reset with a seed from ``rng``.
    n_steps : int
        Environment steps in total (over all copies), rounded down to whole rollouts.
    rng : numpy.random.Generator
        The only source of randomness.
    n_envs, rollout : int
        Copies of the environment and steps per copy per rollout.
    gamma, lam : float
        Discount and GAE's :math:`\lambda`.
    lr, anneal_lr : float, bool
        Adam's learning rate, annealed linearly to 0 over the run when ``anneal_lr``.
    n_epochs, batch_size : int
        Passes over each rollout and minibatch size (None: the whole rollout).
    clip, anneal_clip : float, bool
        The clip range :math:`\epsilon` of the ratio, annealed like the learning rate.
    clip_value : float, optional
        Clip the value's change to :math:`\pm` this (None: no value clipping).
    value_coef, beta : float
        Weights of the value loss and of the entropy bonus.
    max_grad_norm : float, optional
        Clip the global gradient norm (None: no clipping).
    normalize_advantage, orthogonal_init : bool
        The implementation details of the ablation.
    hidden : int
        Width of the two hidden layers of each network.
    bootstrap_truncation : bool
        Bootstrap from :math:`V` at a truncation (correct); False treats it as terminal.
    threads, progress, callback, callback_every
        As :func:`rl101.dqn.dqn` (the callback is called after the first rollout past each
        multiple of ``callback_every`` steps, and after the last).

    Returns
    -------
    Trained
        ``info["clip_fraction"]``: per minibatch, the share of ratios outside
        :math:`1 \pm \epsilon`.

    References
    ----------
    Schulman et al. (2017), Algorithm 1; Schulman et al. (2016) (GAE); Huang et al. (2022)
    (the implementation details); Raffin et al. (2021) (SB3, the RL Zoo).
    """
    return _on_policy("ppo", env, n_steps=n_steps, rng=rng, n_envs=n_envs, rollout=rollout,
                      gamma=gamma, lam=lam, lr=lr, anneal_lr=anneal_lr, n_epochs=n_epochs,
                      batch_size=batch_size, clip=_checks.check_unit(clip, "clip"),
                      anneal_clip=anneal_clip, clip_value=clip_value, value_coef=value_coef,
                      beta=beta, max_grad_norm=max_grad_norm,
                      normalize_advantage=normalize_advantage, orthogonal_init=orthogonal_init,
                      hidden=hidden, bootstrap_truncation=bootstrap_truncation, threads=threads,
                      progress=progress, callback=callback, callback_every=callback_every)


def a2c(env: gym.Env, *, n_steps: int, rng: np.random.Generator, n_envs: int = 8,
        rollout: int = 5, gamma: float = 0.99, lam: float = 1.0, lr: float = 7e-4,
        value_coef: float = 0.5, beta: float = 0.0, max_grad_norm: float | None = 0.5,
        normalize_advantage: bool = False, hidden: int = 64, threads: int | None = 1,
        progress: bool = False, callback: Callable[[int, Trained], Any] | None = None,
        callback_every: int = 10_000) -> Trained:
    r"""Advantage actor-critic, the synchronous A3C (Mnih et al., 2016; "A3C" in the RL 101
    deck: "Advantage: A = R - V(s)").

    ``n_envs`` copies step in lock-step for ``rollout`` steps; the advantages are the
    ``rollout``-step returns minus :math:`V` (:func:`gae` with :math:`\lambda = 1` over the
    short rollout, bootstrapped at its end) and **one** gradient step on
    :func:`actor_critic_loss`-style :math:`-\hat A\log\pi + c(G - V)^2 - \beta H` per rollout
    (no ratio, no clip: the data are used once). Defaults: Stable-Baselines3's A2C (5 steps,
    :math:`\gamma = 0.99`, learning rate :math:`7 \times 10^{-4}`, gradient norm 0.5), but
    with Adam instead of RMSprop. Returns :class:`Trained`.
    """
    return _on_policy("a2c", env, n_steps=n_steps, rng=rng, n_envs=n_envs, rollout=rollout,
                      gamma=gamma, lam=lam, lr=lr, anneal_lr=False, n_epochs=1,
                      batch_size=None, clip=0.0, anneal_clip=False, clip_value=None,
                      value_coef=value_coef, beta=beta, max_grad_norm=max_grad_norm,
                      normalize_advantage=normalize_advantage, orthogonal_init=True,
                      hidden=hidden, bootstrap_truncation=True, threads=threads,
                      progress=progress, callback=callback, callback_every=callback_every)


# -------------------------------------------------------------------------------------------
# SAC: continuous actions, off-policy
# -------------------------------------------------------------------------------------------
class _ContinuousReplay:
    """A FIFO replay memory of (x, a, r, x', terminated) with vector actions."""

    def __init__(self, capacity, obs_dim, act_dim):
        self.capacity = capacity
        self.obs = np.zeros((capacity, obs_dim), np.float32)
        self.next_obs = np.zeros((capacity, obs_dim), np.float32)
        self.action = np.zeros((capacity, act_dim), np.float32)
        self.reward = np.zeros(capacity, np.float32)
        self.terminated = np.zeros(capacity, np.float32)
        self.pos = self.size = 0

    def add(self, x, a, r, x2, term):
        i = self.pos
        self.obs[i], self.action[i], self.reward[i], self.next_obs[i] = x, a, r, x2
        self.terminated[i] = float(term)
        self.pos, self.size = (i + 1) % self.capacity, min(self.size + 1, self.capacity)

    def sample(self, n, rng):
        i = rng.integers(self.size, size=n)
        return tuple(torch.from_numpy(b[i]) for b in (self.obs, self.action, self.reward,
                                                      self.next_obs, self.terminated))


def sac(
    env: gym.Env,
    *,
    n_steps: int,
    rng: np.random.Generator,
    gamma: float = 0.99,
    lr: float = 1e-3,
    hidden: int = 256,
    batch_size: int = 256,
    buffer_size: int = 1_000_000,
    learning_starts: int = 100,
    tau: float = 0.005,
    alpha: float | None = None,
    target_entropy: float | None = None,
    gradient_steps: int = 1,
    threads: int | None = 1,
    progress: bool = False,
    callback: Callable[[int, Trained], Any] | None = None,
    callback_every: int = 1000,
) -> Trained:
    r"""Soft actor-critic (Haarnoja et al., 2018), for a ``Box`` action space.

    Off-policy, from a replay memory (like DQN). Every step after ``learning_starts``
    (before: uniform random actions), on a minibatch:

    * critics: :math:`\min_w \sum_i (Q_{w_i}(x, a) - y)^2` with :math:`y` from
      :func:`sac_targets` -- the **min of two target critics** minus
      :math:`\beta\log\pi(a' \mid x')`, :math:`a' \sim \pi(\cdot \mid x')`;
    * actor: :math:`\min_\theta\ \mathbb E\bigl[\beta \log\pi_\theta(\tilde a \mid x) -
      \min_i Q_{w_i}(x, \tilde a)\bigr]`, :math:`\tilde a` reparameterised (the gradient
      goes through the action into the critic; only the actor's parameters step);
    * temperature :math:`\beta` (``alpha=None``): :math:`\min_{\log\beta} -\log\beta\,(\log\pi +
      \bar{\mathcal H})`, :math:`\bar{\mathcal H} = -\dim\mathcal A` -- raises :math:`\beta`
      when the policy's entropy falls below the target;
    * targets: Polyak averages :math:`w^- \leftarrow \xi w + (1 - \xi) w^-`
      (:func:`rl101.dqn.polyak_update`).

    DDPG (Lillicrap et al., 2016; the RL 101 deck's review question 8) is the deterministic
    ancestor: one critic, a deterministic actor :math:`\mu_\theta(x)` climbing
    :math:`Q(x, \mu_\theta(x))`, Gaussian noise to explore, the same Polyak targets.
    Defaults: RL Baselines3 Zoo's SAC on Pendulum-v1 (learning rate :math:`10^{-3}`,
    256 x 256, batch 256, :math:`\xi` = ``tau`` = 0.005, automatic :math:`\beta`).

    Returns :class:`Trained` (``actor`` a :class:`SquashedGaussianActor`, ``critic`` the two
    Q-networks; ``info["alpha"]`` the temperature after each update).
    """
    rng = _checks.check_rng(rng, "sac")
    _check_env(env, "sac", discrete=False)
    n_steps = _checks.check_positive_int(n_steps, "n_steps", "sac")
    gamma = _checks.check_unit(gamma, "gamma", "sac")
    tau = _checks.check_unit(tau, "tau", "sac")
    _checks.check_positive(lr, "lr", "sac")
    for name, v in (("batch_size", batch_size), ("buffer_size", buffer_size),
                    ("gradient_steps", gradient_steps), ("callback_every", callback_every)):
        _checks.check_positive_int(v, name, "sac")
    check_non_negative_int(learning_starts, "learning_starts", "sac")
    if alpha is not None:
        # a temperature is >= 0: a negative one would reward the actor for *low* entropy
        alpha = _checks.check_number(alpha, "alpha", "sac")
        if alpha < 0:
            raise ValueError(f"sac: the temperature alpha must be >= 0 (or None: learned); "
                             f"got {alpha}")
    if target_entropy is not None:
        target_entropy = _checks.check_number(target_entropy, "target_entropy", "sac")
    _checks.check_callable(callback, "callback", "sac")
    encode, obs_dim = observation_encoder(env.observation_space)
    space = env.action_space
    act_dim = int(np.prod(space.shape))
    low, high = space.low.reshape(act_dim), space.high.reshape(act_dim)
    H_target = -float(act_dim) if target_entropy is None else float(target_entropy)

    with torch_threads(threads):
        g = torch_generator(rng)
        actor = SquashedGaussianActor(obs_dim, act_dim, low, high, hidden, generator=g)
        critics = nn.ModuleList([MLP(obs_dim + act_dim, 1, hidden, activation="relu",
                                     orthogonal=False, generator=g) for _ in range(2)])
        targets = copy.deepcopy(critics)
        for p in targets.parameters():
            p.requires_grad_(False)
        opt_a = torch.optim.Adam(actor.parameters(), lr=lr)
        opt_q = torch.optim.Adam(critics.parameters(), lr=lr)
        log_alpha = torch.zeros(1, requires_grad=True)
        opt_alpha = torch.optim.Adam([log_alpha], lr=lr)
        memory = _ContinuousReplay(buffer_size, obs_dim, act_dim)
        history, losses, evaluations, alphas = [], [], [], []
        start = time.perf_counter()

        def Q(nets, x, a):
            xa = torch.cat([x, a], dim=-1)
            return nets[0](xa)[:, 0], nets[1](xa)[:, 0]

        def snapshot(step):
            info = {"steps": step, "updates": len(losses), "evaluations": evaluations,
                    "seconds": time.perf_counter() - start, "alpha": np.array(alphas)}
            return Trained(actor, critics, np.array(history, dtype=HISTORY_DTYPE),
                           np.array(losses), encode, info)

        obs, _ = env.reset(seed=int(rng.integers(2**31)))
        x = encode(obs)
        ep_ret, ep_len, step = 0.0, 0, 0
        for step in _progress(range(n_steps), progress, "sac"):
            if step < learning_starts:
                a = rng.uniform(low, high).astype(np.float32)
            else:
                with torch.no_grad():
                    noise = torch.from_numpy(rng.standard_normal((1, act_dim)).astype(np.float32))
                    a = actor.sample(torch.from_numpy(x)[None], noise)[0][0].numpy()
            obs2, r, term, trunc, _ = env.step(a.reshape(space.shape))
            x2 = encode(obs2)
            memory.add(x, a, float(r), x2, bool(term))   # truncated: stored as not terminal
            ep_ret += float(r)
            ep_len += 1
            if term or trunc:
                history.append((ep_ret, ep_len, bool(term), step + 1))
                x, ep_ret, ep_len = encode(env.reset()[0]), 0.0, 0
            else:
                x = x2

            if step + 1 >= learning_starts:
                for _ in range(gradient_steps):
                    X, A, R, X2, D = memory.sample(batch_size, rng)
                    alpha_v = float(log_alpha.detach().exp()) if alpha is None else float(alpha)
                    # -- critics: regress on the soft target (no gradient into the target)
                    with torch.no_grad():
                        a2, logp2 = actor.sample(X2, torch.randn(X2.shape[0], act_dim,
                                                                 generator=g))
                        q1t, q2t = Q(targets, X2, a2)
                    y = sac_targets(R, q1t, q2t, logp2, D, gamma=gamma, alpha=alpha_v)
                    q1, q2 = Q(critics, X, A)
                    loss_q = 0.5 * ((q1 - y).pow(2).mean() + (q2 - y).pow(2).mean())
                    opt_q.zero_grad()
                    loss_q.backward()
                    opt_q.step()
                    # -- actor: maximise min Q + alpha H (only the actor's parameters step;
                    # the critics pass the gradient through but get none: frozen meanwhile,
                    # which skips their weight gradients, a third of this backward pass)
                    a_new, logp = actor.sample(X, torch.randn(X.shape[0], act_dim, generator=g))
                    critics.requires_grad_(False)
                    q1p, q2p = Q(critics, X, a_new)
                    loss_a = (alpha_v * logp - torch.min(q1p, q2p)).mean()
                    opt_a.zero_grad()
                    loss_a.backward()
                    critics.requires_grad_(True)
                    opt_a.step()
                    # -- temperature: push the entropy towards the target
                    if alpha is None:
                        loss_al = -(log_alpha * (logp.detach() + H_target)).mean()
                        opt_alpha.zero_grad()
                        loss_al.backward()
                        opt_alpha.step()
                    polyak_update(targets, critics, tau)
                    losses.append(float(loss_q.detach()))
                    alphas.append(alpha_v)

            if callback is not None and ((step + 1) % callback_every == 0 or step + 1 == n_steps):
                out = callback(step + 1, snapshot(step + 1))
                evaluations.append((step + 1, out))
                if out is StopIteration:
                    break
        return snapshot(step + 1)
