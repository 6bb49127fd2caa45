r"""Episode-by-episode actor-critics: the one-step actor-critic (Sutton & Barto, section 13.5)
and the SCOOL deck's REINFORCE with a TD-fitted critic; part of :mod:`rl101.ac`.
"""

from __future__ import annotations

import time

import gymnasium as gym
import numpy as np
import torch

from rl101 import _checks
from rl101._deep import (
    HISTORY_DTYPE,
    MLP,
    Trained,
    adam,
    check_env,
    observation_encoder,
    sample_categorical,
    torch_generator,
    torch_threads,
)
from rl101._units import returns_to_go
from rl101.ac.losses import _categorical


# -------------------------------------------------------------------------------------------
# the result
# -------------------------------------------------------------------------------------------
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
        if bootstrap:   # one Adam, two step sizes (below: one backward pass per step)
            opt = adam([{"params": list(critic.parameters()), "lr": lr_critic},
                        {"params": list(actor.parameters()), "lr": lr_actor}], lr_actor)
        else:
            opt_a, opt_c = adam(actor.parameters(), lr_actor), adam(critic.parameters(), lr_critic)
        history, losses, batch = [], [], []
        start, step = time.perf_counter(), 0
        obs, _ = env.reset(seed=int(rng.integers(2**31)))
        for _ in _progress(range(n_episodes), False, who):
            xs, acts, rews, nxs, terms = [], [], [], [], []
            x, I_t, ret, term, trunc, length = encode(obs), 1.0, 0.0, False, False, 0
            for _ in range(max_steps):
                xt = torch.from_numpy(x)
                if bootstrap:
                    # one forward pass of the actor gives the action and, after the step,
                    # the log pi(a | x) of the update (the actor has not changed in between)
                    logits = actor(xt[None])
                    a = int(sample_categorical(logits, rng)[0])
                else:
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
                    logp, _ = _categorical(logits, torch.tensor([a]))
                    scale = (I_t if discount_actor else 1.0) * float(delta.detach())
                    # both steps from one backward pass: the critic's loss 0.5 delta^2 depends
                    # on w only (semi-gradient: v2 is a constant) and the actor's on theta
                    # only (delta enters it as a number), so the sum's gradient is the two
                    # gradients, and one Adam with two step sizes makes the two steps
                    opt.zero_grad()
                    (0.5 * delta.pow(2) - scale * logp[0]).backward()
                    opt.step()
                    losses.append(float(delta.detach()) ** 2)
                    I_t *= gamma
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
        return Trained({"actor": actor, "critic": critic}, np.array(history, dtype=HISTORY_DTYPE),
                       np.array(losses),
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
        G = returns_to_go(rews, gamma)     # Q-hat_{k,t}: the returns-to-go, backwards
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
