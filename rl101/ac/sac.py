r"""Soft actor-critic for continuous actions (Haarnoja et al., 2018): the squashed Gaussian
actor and the off-policy loop; part of :mod:`rl101.ac`.
"""

from __future__ import annotations

import copy
import time
from collections.abc import Callable
from typing import Any

import gymnasium as gym
import numpy as np
import torch
from torch import nn

from rl101 import _checks
from rl101._deep import (
    HISTORY_DTYPE,
    MLP,
    ReplayBuffer,
    Trained,
    adam,
    check_non_negative_int,
    observation_encoder,
    polyak_update,
    torch_generator,
    torch_threads,
)
from rl101.ac.episodic import _check_env, _progress
from rl101.ac.losses import sac_targets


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
        low, high = (np.broadcast_to(np.asarray(b, dtype=np.float32), (act_dim,))
                     for b in (low, high))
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


class TwinQ(nn.Module):
    r"""SAC's two critics :math:`Q_{w_1}, Q_{w_2}` in one module: two :class:`MLP`\ s (ReLU,
    two hidden layers) drawn from ``generator`` one after the other, exactly as two separate
    networks would be, their weights then stacked so that one batched matrix product per layer
    evaluates both (half the operations of two networks: about 0.65 ms instead of 1.7 ms for a
    forward and backward pass of two 64 x 64 critics on a batch of 64, one CPU thread).

    ``twin(xa)``: (B, in_dim) -> (2, B), row i is :math:`Q_{w_{i+1}}`; iterating gives the two
    critics one at a time, each a callable (B, in_dim) -> (B, 1) like an :class:`MLP`.
    """

    def __init__(self, in_dim: int, hidden: int | tuple[int, int] = 256, *,
                 generator: torch.Generator | None = None) -> None:
        super().__init__()
        nets = [MLP(in_dim, 1, hidden, activation="relu", orthogonal=False, generator=generator)
                for _ in range(2)]
        layers = [[m for m in n.net if isinstance(m, nn.Linear)] for n in nets]
        # layer k: weight (2, fan_in, fan_out) (nn.Linear's transposed), bias (2, 1, fan_out)
        self.weight = nn.ParameterList(
            nn.Parameter(torch.stack([net[k].weight.detach().T for net in layers]).contiguous())
            for k in range(3))
        self.bias = nn.ParameterList(
            nn.Parameter(torch.stack([net[k].bias.detach() for net in layers])[:, None, :]
                         .contiguous()) for k in range(3))

    def _layers(self, h: torch.Tensor, i: int | None = None) -> torch.Tensor:
        """Both critics on (2, B, in_dim) (``i`` None), or critic ``i`` on (B, in_dim)."""
        for k, (w, b) in enumerate(zip(self.weight, self.bias, strict=True)):
            h = torch.baddbmm(b, h, w) if i is None else torch.addmm(b[i], h, w[i])
            if k < 2:
                h = torch.relu(h)
        return h

    def forward(self, xa: torch.Tensor) -> torch.Tensor:
        """(B, in_dim) -> (2, B)."""
        return self._layers(xa.expand(2, *xa.shape))[..., 0]

    def __len__(self) -> int:
        return 2

    def __iter__(self):
        return iter((_Critic(self, 0), _Critic(self, 1)))


class _Critic:
    """One of a :class:`TwinQ`'s critics: (B, in_dim) -> (B, 1)."""

    def __init__(self, twin: TwinQ, i: int) -> None:
        self.twin, self.i = twin, i

    def __call__(self, xa: torch.Tensor) -> torch.Tensor:
        return self.twin._layers(xa, self.i)


# -------------------------------------------------------------------------------------------
# SAC: continuous actions, off-policy
# -------------------------------------------------------------------------------------------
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
    Q-networks as a :class:`TwinQ`; ``info["alpha"]`` the temperature after each update).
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
        critics = TwinQ(obs_dim + act_dim, hidden, generator=g)
        targets = copy.deepcopy(critics)
        for p in targets.parameters():
            p.requires_grad_(False)
        opt_a = adam(actor.parameters(), lr)
        critic_params = list(critics.parameters())
        opt_q = adam(critic_params, lr)
        log_alpha = torch.zeros(1, requires_grad=True)
        opt_alpha = adam([log_alpha], lr)
        memory = ReplayBuffer(buffer_size, obs_dim, act_dim=act_dim)
        history, losses, evaluations, alphas = [], [], [], []
        start = time.perf_counter()

        def Q(nets, x, a):
            q = nets(torch.cat([x, a], dim=-1))
            return q[0], q[1]

        def snapshot(step):
            info = {"steps": step, "updates": len(losses), "evaluations": evaluations,
                    "seconds": time.perf_counter() - start, "alpha": np.array(alphas)}
            return Trained({"actor": actor, "critic": critics},
                           np.array(history, dtype=HISTORY_DTYPE), np.array(losses), encode,
                           info, kind="gaussian")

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
                    batch = memory.sample(batch_size, rng)
                    X, A, R, X2, D = (torch.from_numpy(b) for b in batch[:5])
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
                    for p in critic_params:
                        p.requires_grad_(False)
                    q1p, q2p = Q(critics, X, a_new)
                    loss_a = (alpha_v * logp - torch.min(q1p, q2p)).mean()
                    opt_a.zero_grad()
                    loss_a.backward()
                    for p in critic_params:
                        p.requires_grad_(True)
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
