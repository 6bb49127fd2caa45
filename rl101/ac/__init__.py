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
that a wrong mask can be computed on purpose). A truncated step (a time limit, CartPole's 500)
bootstraps from ``next_value``; a terminated one does not.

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

# Layout: a package (the flat module had grown past 1,000 lines): losses.py (the pure units),
# episodic.py (one-step actor-critic, REINFORCE with a critic), onpolicy.py (PPO, A2C),
# sac.py (SAC). Every public name is re-exported here: ``from rl101 import ac; ac.ppo(...)``.
from rl101._deep import HISTORY_DTYPE, MLP, Trained, evaluate, value_loss  # noqa: F401
from rl101.ac.episodic import (  # noqa: F401
    one_step_actor_critic,
    reinforce_with_critic,
)
from rl101.ac.losses import (  # noqa: F401
    actor_critic_loss,
    gae,
    n_step_returns,
    ppo_clip_loss,
    sac_targets,
    td_errors,
)
from rl101.ac.onpolicy import (  # noqa: F401
    a2c,
    ppo,
)
from rl101.ac.sac import (  # noqa: F401
    SquashedGaussianActor,
    TwinQ,
    sac,
)

__all__ = [
    "HISTORY_DTYPE",
    "MLP",
    "SquashedGaussianActor",
    "Trained",
    "TwinQ",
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
