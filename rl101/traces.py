r"""Eligibility traces: TD(lambda), SARSA(lambda) and Watkins's Q(lambda).

"When reaching the goal for the first time, only the last (x, a) pair is modified. Previous
pairs also had a role since they led to the last pair; they may be rewarded too, less and less
as they are further away" (the SCOOL deck). Each pair keeps an eligibility :math:`e(x, a)`, marked
when the pair is visited and decayed by :math:`\gamma\lambda` every step; every TD error
:math:`\delta` then updates all pairs in proportion to their eligibility:

.. math:: Q \leftarrow Q + \alpha\, \delta\, e, \qquad e \leftarrow \gamma \lambda\, e

Two ways to mark a visit (``traces=``):

* ``"accumulating"``: :math:`e(x, a) \leftarrow e(x, a) + 1` (the SCOOL deck's algorithm);
* ``"replacing"``: :math:`e(x, a) \leftarrow 1` ("e(x, a) is set to 1 when this pair is
  visited", the deck's prose; Singh & Sutton 1996).

:func:`trace_update` is the pure trace step, for the exercises. The learners' arguments,
exploration, schedules, environment factories, history and seeding are those of
:mod:`rl101.control`; the updates are exact (every pair, every step, vectorised), as in the
deck's ``for (x, a) in X x A`` loop.

References: Sutton & Barto (2018), chapter 12 (12.2 TD(lambda), 12.7 SARSA(lambda), 12.10
Watkins's Q(lambda)) and, for the tabular algorithms in the deck's form, the first edition
(1998), sections 7.3-7.6 and 7.8 (replacing traces); Watkins (1989); Singh & Sutton (1996);
the SCOOL deck (eligibility traces, the Q(lambda) algorithm, Q(lambda = 0.9) vs Q-learning
over 100 runs in the maze).
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from rl101 import _checks as ck
from rl101 import _modelfree as mf
from rl101.control import Learned
from rl101.schedules import Schedule

__all__ = ["TRACES", "q_lambda", "sarsa_lambda", "td_lambda", "trace_update"]

#: The trace kinds.
TRACES = ("accumulating", "replacing")
_EXPLORATION = ("epsilon", "softmax")


def trace_update(e, s: int, a: int | None = None, *, gamma: float, lam: float,
                 kind: str = "accumulating") -> np.ndarray:
    r"""One step of an eligibility trace, returned as a new array (``e`` is not modified).

    Decay every trace, then mark the visited state (``a=None``, ``e`` of shape (S,)) or pair
    (``e`` of shape (S, A)):

    .. math:: e \leftarrow \gamma \lambda\, e, \qquad
              e(s, a) \leftarrow \begin{cases} e(s, a) + 1 & \text{accumulating} \\
              1 & \text{replacing} \end{cases}

    Used before the update :math:`Q \leftarrow Q + \alpha \delta e` of the same step, this is
    the SCOOL deck's loop (mark, update, then decay) with the decay moved to the start of the
    next step: the updates are identical.

    Sutton & Barto (2018), equation 12.5 (accumulating); Singh & Sutton (1996) (replacing).
    """
    e = np.array(e, dtype=float)
    gamma = ck.check_unit(gamma, "gamma")
    lam = ck.check_unit(lam, "lam")
    kind = ck.check_kind(kind, TRACES, "kind")
    if a is None:
        if e.ndim != 1:
            raise ValueError(f"a state trace has shape (S,); got {e.shape} (pass a for (S, A))")
        index = (s,)
    else:
        if e.ndim != 2:
            raise ValueError(f"a state-action trace has shape (S, A); got {e.shape}")
        index = (s, a)
    for name, value, n in zip(("s", "a"), index, e.shape, strict=False):
        ck.check_index(value, n, name, "trace_update")
    e *= gamma * lam
    if kind == "accumulating":
        e[index] += 1.0
    else:
        e[index] = 1.0
    return e


# -------------------------------------------------------------------------------------------
# TD(lambda): evaluation
# -------------------------------------------------------------------------------------------
def td_lambda(
    env,
    policy,
    *,
    n_episodes: int,
    gamma: float,
    lam: float,
    alpha: float | Schedule,
    rng: np.random.Generator,
    traces: str = "accumulating",
    V0=None,
    max_steps: int | None = None,
    callback: Callable[[int, np.ndarray], object] | None = None,
) -> np.ndarray:
    r"""Backward-view TD(lambda) evaluation of a fixed policy.

    At every step :math:`s \xrightarrow{a \sim \pi(s)} (r, s')`:

    .. math:: \delta = r + \gamma V(s') - V(s), \qquad
              e \leftarrow \gamma\lambda e,\ e(s) \mathrel{+}= 1 \ (\text{or } = 1), \qquad
              V \leftarrow V + \alpha\, \delta\, e

    (:math:`V(s') = 0` when :math:`s'` is terminal); traces are reset at each episode.
    :math:`\lambda = 0` is TD(0); :math:`\lambda = 1` with accumulating traces is, offline,
    every-visit Monte Carlo.

    Parameters as :func:`rl101.td.td0`, plus ``lam`` in [0, 1] and ``traces``
    (``"accumulating"`` or ``"replacing"``). With a ``per="visit"`` step size the step of the
    update at time ``t`` is ``alpha(n(s_t))``.

    Returns
    -------
    V : ndarray (S,)

    References: Sutton (1988); Sutton & Barto (2018), section 12.2.
    """
    rng = ck.check_rng(rng, "td_lambda")
    n_episodes = ck.check_positive_int(n_episodes, "n_episodes")
    gamma = ck.check_unit(gamma, "gamma")
    lam = ck.check_unit(lam, "lam")
    traces = ck.check_kind(traces, TRACES, "traces")
    alpha_s = mf.alpha_schedule(alpha)
    cap = mf.check_max_steps(max_steps)
    ck.check_callable(callback, "callback")
    source = mf.EnvSource(env, "td_lambda")
    S, A = source.n_states, source.n_actions
    V = mf.initial_v(V0, S)
    e = np.zeros(S)
    draw = mf.uniform_stream(rng).__next__
    act = mf.policy_sampler(policy, S, A, draw, rng, "td_lambda")
    per = alpha_s.per
    decay = gamma * lam
    accumulate = traces == "accumulating"
    n_s = [0] * S
    t = 0
    for ep in range(n_episodes):
        env_ep = source.env(ep)
        step = env_ep.step
        s = source.reset(env_ep, rng)
        alpha_v = alpha_s(ep) if per == "episode" else 0.0
        e[:] = 0.0
        n = 0
        while n < cap:
            s2, r, terminated, truncated, _ = step(act(s))
            if per == "step":
                alpha_v = alpha_s(t)
            elif per == "visit":
                alpha_v = alpha_s(n_s[s])
                n_s[s] += 1
            delta = (r if terminated else r + gamma * V[s2]) - V[s]
            e *= decay
            if accumulate:
                e[s] += 1.0
            else:
                e[s] = 1.0
            V += (alpha_v * delta) * e
            n += 1
            t += 1
            if terminated or truncated:
                break
            s = s2
        if callback is not None:
            callback(ep, V.copy())
    return V


# -------------------------------------------------------------------------------------------
# SARSA(lambda) and Watkins's Q(lambda): control
# -------------------------------------------------------------------------------------------
def sarsa_lambda(
    env,
    *,
    n_episodes: int,
    gamma: float,
    lam: float,
    alpha: float | Schedule,
    epsilon: float | Schedule = 0.1,
    rng: np.random.Generator,
    traces: str = "accumulating",
    Q0=None,
    max_steps: int | None = None,
    exploration: str = "epsilon",
    temperature: float | Schedule = 1.0,
    progress: bool = False,
    callback: Callable[[int, np.ndarray], object] | None = None,
) -> Learned:
    r"""SARSA(lambda): on-policy TD control with eligibility traces.

    From :math:`(s, a)`, observe :math:`r, s'`, choose :math:`a'` with the behaviour policy,

    .. math:: \delta = r + \gamma Q(s', a') - Q(s, a), \qquad
              e \leftarrow \gamma\lambda e,\ e(s, a) \mathrel{+}= 1 \ (\text{or } = 1), \qquad
              Q \leftarrow Q + \alpha\, \delta\, e

    Parameters and return value as :func:`rl101.control.sarsa`, plus ``lam`` in [0, 1] and
    ``traces``. ``lam = 0`` is SARSA.

    References: Rummery & Niranjan (1994); Sutton & Barto (2018), section 12.7.
    """
    return _lambda_control(False, "sarsa_lambda", env, n_episodes=n_episodes, gamma=gamma,
                           lam=lam, alpha=alpha, epsilon=epsilon, rng=rng, traces=traces,
                           Q0=Q0, max_steps=max_steps, exploration=exploration,
                           temperature=temperature, progress=progress, callback=callback)


def q_lambda(
    env,
    *,
    n_episodes: int,
    gamma: float,
    lam: float,
    alpha: float | Schedule,
    epsilon: float | Schedule = 0.1,
    rng: np.random.Generator,
    traces: str = "accumulating",
    Q0=None,
    max_steps: int | None = None,
    exploration: str = "epsilon",
    temperature: float | Schedule = 1.0,
    progress: bool = False,
    callback: Callable[[int, np.ndarray], object] | None = None,
) -> Learned:
    r"""Watkins's Q(lambda), the SCOOL deck's algorithm.

    Per episode, :math:`e \leftarrow 0`; choose :math:`a_0` in :math:`x_0`. Then, each step:
    emit :math:`a_t`, observe :math:`r_t, x_{t+1}`; choose :math:`a_{t+1}` with the behaviour
    policy; let :math:`a^* = \arg\max_a Q(x_{t+1}, a)` (:math:`a^* = a_{t+1}` if it ties for
    the max);

    .. math:: \delta = r_t + \gamma Q(x_{t+1}, a^*) - Q(x_t, a_t), \qquad
              e(x_t, a_t) \mathrel{+}= 1, \qquad Q \leftarrow Q + \alpha\, \delta\, e

    .. math:: e \leftarrow \begin{cases} \gamma\lambda\, e & \text{if } a_{t+1} = a^*
              \ (\text{a greedy action}) \\ 0 & \text{otherwise (exploratory: the traces
              are cut)} \end{cases}

    Cutting the traces after an exploratory action keeps the backups off-policy: the return
    credited to earlier pairs is that of the greedy policy, whose values Q(lambda) learns.
    ``lam = 0`` is Q-learning.

    Parameters and return value as :func:`rl101.control.q_learning`, plus ``lam`` in [0, 1]
    and ``traces``.

    References: Watkins (1989); Sutton & Barto (2018), section 12.10 (first edition, 7.6);
    the SCOOL deck (the Q(lambda) algorithm; Q(lambda = 0.9) vs Q-learning in the maze).
    """
    return _lambda_control(True, "q_lambda", env, n_episodes=n_episodes, gamma=gamma,
                           lam=lam, alpha=alpha, epsilon=epsilon, rng=rng, traces=traces,
                           Q0=Q0, max_steps=max_steps, exploration=exploration,
                           temperature=temperature, progress=progress, callback=callback)


def _lambda_control(watkins, who, env, *, n_episodes, gamma, lam, alpha, epsilon, rng,
                    traces, Q0, max_steps, exploration, temperature, progress,
                    callback) -> Learned:
    rng, n_episodes, gamma, alpha_s, exploration, x_s, cap, source = mf.control_setup(
        who, env, n_episodes=n_episodes, gamma=gamma, alpha=alpha, epsilon=epsilon, rng=rng,
        max_steps=max_steps, exploration=exploration, temperature=temperature,
        callback=callback, explorations=_EXPLORATION)
    lam = ck.check_unit(lam, "lam")
    traces = ck.check_kind(traces, TRACES, "traces")
    S, A = source.n_states, source.n_actions
    Q = mf.initial_q(Q0, S, A)
    e = np.zeros((S, A))
    Qf, ef = Q.reshape(-1), e.reshape(-1)  # flat views: one index per pair
    scratch = np.empty(S * A)

    draw = mf.uniform_stream(rng).__next__
    choose = mf.make_chooser(A, exploration, draw)
    alpha_per, x_per = alpha_s.per, x_s.per
    n_sa = [0] * (S * A)
    n_s = [0] * S
    decay = gamma * lam
    accumulate = traces == "accumulating"
    history = mf.new_history(n_episodes)
    t = 0

    def param(s: int, x_ep: float) -> float:
        if x_per == "episode":
            return x_ep
        if x_per == "step":
            return x_s(t)
        k = n_s[s]
        n_s[s] = k + 1
        return x_s(k)

    for ep in mf.progress_iter(n_episodes, progress, who):
        env_ep = source.env(ep)
        step = env_ep.step
        s = source.reset(env_ep, rng)
        alpha_v = alpha_s(ep) if alpha_per == "episode" else 0.0
        x_ep = x_s(ep) if x_per == "episode" else 0.0
        ef[:] = 0.0
        G, n, terminated = 0.0, 0, False
        row = Q[s].tolist()
        a = choose(row, param(s, x_ep))
        while n < cap:
            s2, r, terminated, truncated, _ = step(a)
            G += r
            n += 1
            i = s * A + a
            if alpha_per == "step":
                alpha_v = alpha_s(t)
            elif alpha_per == "visit":
                alpha_v = alpha_s(n_sa[i])
                n_sa[i] += 1
            t += 1
            greedy = True
            if terminated:
                delta = r - Qf[i]
                a2 = 0
            else:
                row2 = Q[s2].tolist()
                a2 = choose(row2, param(s2, x_ep))
                m = max(row2)
                if watkins:
                    greedy = row2[a2] == m  # a2 ties for the max: a* = a2
                    delta = r + gamma * m - Qf[i]
                else:
                    delta = r + gamma * row2[a2] - Qf[i]
            # mark, update every pair, then decay (or cut after an exploratory action)
            if accumulate:
                ef[i] += 1.0
            else:
                ef[i] = 1.0
            np.multiply(ef, alpha_v * delta, out=scratch)
            Qf += scratch
            if greedy:
                ef *= decay
            else:
                ef[:] = 0.0
            if terminated or truncated:
                break
            s, a = s2, a2
        history[ep] = (G, n, terminated)
        if callback is not None:
            callback(ep, Q.copy())
    return Learned(Q.copy(), history)
