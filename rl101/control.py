r"""Model-free control with action values: Q-learning, SARSA and expected SARSA.

Each learner interacts with a Gymnasium environment with ``Discrete`` observation and action
spaces, learns a table ``Q`` of shape ``(S, A)`` and returns ``Learned(Q, history)``, where
``history`` is a structured array with one row per episode: ``history["return"]`` (the
undiscounted sum of rewards), ``history["length"]`` (steps) and ``history["terminated"]``
(``False`` when a time limit cut the episode), so that learning curves need no re-run.

Common conventions (see :func:`q_learning` for the full parameter list):

* **Exploration.** Epsilon-greedy (``exploration="epsilon"``): with probability
  :math:`\epsilon` a uniformly random action, otherwise a greedy one; or softmax
  (``exploration="softmax"``, the SCOOL deck): :math:`\pi(a \mid s) \propto e^{Q(s, a) / \tau}`.
  Greedy ties are broken uniformly at random with the run's ``rng`` (so an all-zero initial
  ``Q`` gives a random walk, not "always North").
* **Schedules.** ``alpha``, ``epsilon`` and ``temperature`` are numbers or schedules of the
  episode, the step or the visit count (:mod:`rl101.schedules`).
* **Environments that change.** ``env`` may be a callable ``episode -> env``: the maze whose
  goal moves at episode 60 is ``rl101.envs.maze_schedule("goal_nearby", 60)``.
* **Randomness.** All of it comes from ``rng``: exploration, tie-breaking, and the seed of the
  first ``reset`` of each environment object (``int(rng.integers(2**31))``); the same seed
  gives the same ``Q`` and ``history``.
* **Episode ends.** A terminal transition's target is the reward alone; a truncated one
  (time limit, ``max_steps``) still bootstraps from the next state.

The single updates :func:`q_update`, :func:`sarsa_update` and :func:`expected_sarsa_update`
are pure functions (they return a new table) for the worked examples and the exercises.

References: Sutton & Barto (2018), sections 6.4-6.6 (SARSA, Q-learning, expected SARSA; the
cliff, example 6.6), 2.3 (epsilon-greedy) and 13.2 (softmax); Watkins (1989); Rummery &
Niranjan (1994); van Seijen et al. (2009); the SCOOL deck (Q-learning, softmax and
epsilon-greedy exploration, the maze), the fourth (Q-learning and SARSA, decay schedules) and
the fifth (the gridworld worked example).
"""

from __future__ import annotations

from collections.abc import Callable
from typing import NamedTuple

import numpy as np

from rl101 import _checks as ck
from rl101 import _modelfree as mf
from rl101.schedules import Schedule

__all__ = [
    "HISTORY_DTYPE",
    "Learned",
    "cumulative_regret",
    "double_q_learning",
    "double_q_update",
    "epsilon_greedy",
    "evaluate_policy",
    "expected_sarsa",
    "expected_sarsa_update",
    "exploration_function",
    "greedy_action",
    "q_learning",
    "q_learning_explore",
    "q_update",
    "q_update_explore",
    "sarsa",
    "sarsa_update",
    "softmax_action",
    "softmax_probabilities",
]

HISTORY_DTYPE = mf.HISTORY_DTYPE

_QL, _SARSA, _EXPECTED = 0, 1, 2
_EXPLORATION = ("epsilon", "softmax")


class Learned(NamedTuple):
    """What a control learner returns.

    ``Q`` : ndarray (S, A), the learned action values.
    ``history`` : structured ndarray (n_episodes,) with fields ``"return"`` (float, the
    undiscounted sum of the episode's rewards), ``"length"`` (int, its number of steps) and
    ``"terminated"`` (bool, ``False`` if a time limit cut it).
    """

    Q: np.ndarray
    history: np.ndarray

    @property
    def pi(self) -> np.ndarray:
        """The greedy policy (S,) of ``Q`` (lowest index among ties)."""
        return self.Q.argmax(axis=1)

    @property
    def V(self) -> np.ndarray:
        r"""The greedy values :math:`\max_a Q(s, a)`, shape (S,)."""
        return self.Q.max(axis=1)


# -------------------------------------------------------------------------------------------
# action selection (public, for the exercises; the learners use an allocation-free copy)
# -------------------------------------------------------------------------------------------
def _row(Q_row, who: str) -> np.ndarray:
    row = np.asarray(Q_row, dtype=float)
    if row.ndim != 1 or row.size == 0:
        raise ValueError(f"{who} needs one row of action values (A,); got shape {row.shape}")
    if not np.all(np.isfinite(row)):
        raise ValueError(f"{who}: the action values contain NaN or infinite entries")
    return row


def greedy_action(Q_row, rng: np.random.Generator) -> int:
    r""":math:`\arg\max_a Q(s, a)` with ties broken uniformly at random.

    ``Q_row`` (A,); returns an int.
    """
    ck.check_rng(rng, "greedy_action")
    row = _row(Q_row, "greedy_action")
    ties = np.flatnonzero(row == row.max())
    return int(ties[0] if len(ties) == 1 else ties[rng.integers(len(ties))])


def epsilon_greedy(Q_row, epsilon: float, rng: np.random.Generator) -> int:
    r"""An epsilon-greedy action.

    .. math:: \pi(a \mid s) = \frac{\epsilon}{|\mathcal{A}|}
              + (1 - \epsilon)\, \frac{[a \in \arg\max_b Q(s, b)]}{|\arg\max_b Q(s, b)|}

    With probability ``epsilon`` a uniformly random action (possibly the greedy one, as in the
    topic notes: "if n <= epsilon, choose random action"), otherwise a greedy action, ties
    broken uniformly at random. ``Q_row`` (A,); returns an int.

    Sutton & Barto (2018), section 2.3.
    """
    ck.check_rng(rng, "epsilon_greedy")
    row = _row(Q_row, "epsilon_greedy")
    eps = ck.check_unit(epsilon, "epsilon")
    if rng.random() < eps:
        return int(rng.integers(row.size))
    return greedy_action(row, rng)


def softmax_probabilities(Q_row, temperature: float) -> np.ndarray:
    r"""The softmax (Boltzmann) policy :math:`\pi(a \mid s) = e^{Q(s,a)/\tau} / \sum_b
    e^{Q(s,b)/\tau}`, computed stably; ``Q_row`` (A,) -> (A,)."""
    row = _row(Q_row, "softmax_probabilities")
    tau = ck.check_positive(temperature, "temperature", "softmax_probabilities")
    z = np.exp((row - row.max()) / tau)
    return z / z.sum()


def softmax_action(Q_row, temperature: float, rng: np.random.Generator) -> int:
    r"""An action drawn from the softmax policy, the SCOOL deck:

    .. math:: p(a) = \frac{e^{Q(x, a) / \tau}}{\sum_b e^{Q(x, b) / \tau}}

    "When :math:`\tau` is large, uniformly random selection; :math:`\tau` close to 0, greedy
    selection." ``Q_row`` (A,); returns an int. Sutton & Barto (2018), section 13.2.
    """
    ck.check_rng(rng, "softmax_action")
    p = softmax_probabilities(Q_row, temperature)
    return int(min(np.searchsorted(np.cumsum(p), rng.random() * p.sum(), side="right"),
                   p.size - 1))


# -------------------------------------------------------------------------------------------
# single updates (pure)
# -------------------------------------------------------------------------------------------
def _check_update(Q, s, a, alpha, gamma, who):
    Q = np.array(Q, dtype=float)
    if Q.ndim != 2:
        raise ValueError(f"{who} needs Q of shape (S, A); got {Q.shape}")
    S, A = Q.shape
    ck.check_index(s, S, "s", who)
    ck.check_index(a, A, "a", who)
    alpha = ck.check_unit(alpha, "alpha")
    gamma = ck.check_unit(gamma, "gamma")
    return Q, alpha, gamma


def q_update(Q, s: int, a: int, r: float, s2: int, done: bool, *, alpha: float,
             gamma: float) -> np.ndarray:
    r"""One Q-learning update, returned as a new table (``Q`` is not modified).

    .. math:: Q(s, a) \leftarrow Q(s, a) + \alpha \left[r + \gamma \max_{a'} Q(s', a')
              - Q(s, a)\right]

    with the bracket's :math:`\gamma \max` term dropped when ``done`` (``s2`` terminal).
    ``Q`` (S, A) -> (S, A). The topic notes' worked example: :math:`Q((5,5), N) = 8.25`,
    :math:`r = -1`, :math:`\max_{a'} Q((5,6), a') = 10`, :math:`\alpha = 0.1`,
    :math:`\gamma = 1` give :math:`8.25 + 0.1\,(-1 + 10 - 8.25) = 8.325`.

    Sutton & Barto (2018), equation 6.8; Watkins (1989).
    """
    Q, alpha, gamma = _check_update(Q, s, a, alpha, gamma, "q_update")
    target = float(r) if done else float(r) + gamma * Q[s2].max()
    Q[s, a] += alpha * (target - Q[s, a])
    return Q


def sarsa_update(Q, s: int, a: int, r: float, s2: int, a2: int, done: bool, *, alpha: float,
                 gamma: float) -> np.ndarray:
    r"""One SARSA update, returned as a new table.

    .. math:: Q(s, a) \leftarrow Q(s, a) + \alpha \left[r + \gamma Q(s', a') - Q(s, a)\right]

    where ``a2`` :math:`= a'` is the action actually taken next (on-policy); no bootstrap
    term when ``done``. ``Q`` (S, A) -> (S, A). Sutton & Barto (2018), equation 6.7.
    """
    Q, alpha, gamma = _check_update(Q, s, a, alpha, gamma, "sarsa_update")
    target = float(r) if done else float(r) + gamma * Q[s2, a2]
    Q[s, a] += alpha * (target - Q[s, a])
    return Q


def expected_sarsa_update(Q, s: int, a: int, r: float, s2: int, done: bool, *, alpha: float,
                          gamma: float, epsilon: float) -> np.ndarray:
    r"""One expected-SARSA update under the epsilon-greedy policy, returned as a new table.

    .. math:: Q(s, a) \leftarrow Q(s, a) + \alpha \left[r + \gamma \sum_{a'} \pi(a' \mid s')
              Q(s', a') - Q(s, a)\right]

    ``Q`` (S, A) -> (S, A). Sutton & Barto (2018), equation 6.9.
    """
    Q, alpha, gamma = _check_update(Q, s, a, alpha, gamma, "expected_sarsa_update")
    eps = ck.check_unit(epsilon, "epsilon")
    if done:
        target = float(r)
    else:
        p = mf.policy_probabilities(Q[s2].tolist(), eps, "epsilon")
        target = float(r) + gamma * float(np.dot(p, Q[s2]))
    Q[s, a] += alpha * (target - Q[s, a])
    return Q


# -------------------------------------------------------------------------------------------
# the learners
# -------------------------------------------------------------------------------------------
def q_learning(
    env,
    *,
    n_episodes: int,
    gamma: float,
    alpha: float | Schedule,
    epsilon: float | Schedule = 0.1,
    rng: np.random.Generator,
    Q0=None,
    max_steps: int | None = None,
    exploration: str = "epsilon",
    temperature: float | Schedule = 1.0,
    progress: bool = False,
    callback: Callable[[int, np.ndarray], object] | None = None,
) -> Learned:
    r"""Tabular Q-learning (off-policy TD control).

    Every step, in state :math:`s` the behaviour policy (epsilon-greedy or softmax on ``Q``)
    picks :math:`a`; the environment returns :math:`r, s'`; then

    .. math:: Q(s, a) \leftarrow Q(s, a) + \alpha \left[r + \gamma \max_{a'} Q(s', a')
              - Q(s, a)\right]

    (no :math:`\max` term when :math:`s'` is terminal).

    Parameters
    ----------
    env : gymnasium.Env or callable
        An environment with ``Discrete`` observation and action spaces, or a callable
        ``episode -> env`` returning the environment of each episode (same spaces), for
        non-stationary experiments (:func:`rl101.envs.maze_schedule`).
    n_episodes : int
        Number of episodes.
    gamma : float
        Discount factor in [0, 1].
    alpha : float or Schedule
        Step size in [0, 1], or a schedule (:mod:`rl101.schedules`; ``inverse_count()`` is
        :math:`1 / (1 + n(s, a))`).
    epsilon : float or Schedule
        Exploration rate of epsilon-greedy exploration, in [0, 1] (default 0.1).
    rng : numpy.random.Generator
        The only source of randomness.
    Q0 : float or ndarray (S, A), optional
        Initial values (default 0; a large value is "optimism in the face of uncertainty").
    max_steps : int, optional
        Cut episodes after this many steps (a truncation: the last update still bootstraps).
        Default: the environment's own time limit, with a safety net of 100 000 steps.
    exploration : {"epsilon", "softmax"}
        The behaviour policy.
    temperature : float or Schedule
        :math:`\tau > 0` of softmax exploration (default 1).
    progress : bool
        Show a tqdm progress bar over episodes.
    callback : callable, optional
        ``callback(episode, Q)`` after each episode, with a copy of ``Q`` (S, A): snapshots,
        greedy-policy evaluations, figures.

    Returns
    -------
    Learned
        ``Q`` (S, A) and ``history`` (n_episodes,) with fields ``return``, ``length``,
        ``terminated``.

    Raises
    ------
    TypeError
        ``env`` not an Env (or factory) with Discrete spaces, ``rng`` not a Generator,
        ``n_episodes`` not an integer, ``callback`` not callable, a non-number where a number
        or schedule is expected.
    ValueError
        ``gamma`` or ``alpha`` or ``epsilon`` outside [0, 1], a non-positive temperature, a
        wrongly shaped ``Q0``, an unknown ``exploration``.

    References
    ----------
    Watkins (1989); Sutton & Barto (2018), section 6.5; the SCOOL deck (Q-learning, softmax /
    epsilon exploration), the Aguzzi deck (the full algorithm).
    """
    return _td_control(_QL, "q_learning", env, n_episodes=n_episodes, gamma=gamma, alpha=alpha,
                       epsilon=epsilon, rng=rng, Q0=Q0, max_steps=max_steps,
                       exploration=exploration, temperature=temperature, progress=progress,
                       callback=callback)


def sarsa(
    env,
    *,
    n_episodes: int,
    gamma: float,
    alpha: float | Schedule,
    epsilon: float | Schedule = 0.1,
    rng: np.random.Generator,
    Q0=None,
    max_steps: int | None = None,
    exploration: str = "epsilon",
    temperature: float | Schedule = 1.0,
    progress: bool = False,
    callback: Callable[[int, np.ndarray], object] | None = None,
) -> Learned:
    r"""Tabular SARSA (on-policy TD control).

    From :math:`(s, a)` the environment returns :math:`r, s'`; the behaviour policy picks
    :math:`a'` in :math:`s'`, then

    .. math:: Q(s, a) \leftarrow Q(s, a) + \alpha \left[r + \gamma Q(s', a') - Q(s, a)\right]

    and :math:`a'` is the action taken next. It learns the value of the exploring policy
    itself, hence the "safe path" along the cliff (Sutton & Barto, example 6.6). With
    ``epsilon`` decaying to 0 (GLIE) it converges to :math:`Q^*`.

    Parameters and return value as :func:`q_learning`.

    References
    ----------
    Rummery & Niranjan (1994); Sutton & Barto (2018), section 6.4; the Aguzzi deck (SARSA,
    on-policy).
    """
    return _td_control(_SARSA, "sarsa", env, n_episodes=n_episodes, gamma=gamma, alpha=alpha,
                       epsilon=epsilon, rng=rng, Q0=Q0, max_steps=max_steps,
                       exploration=exploration, temperature=temperature, progress=progress,
                       callback=callback)


def expected_sarsa(
    env,
    *,
    n_episodes: int,
    gamma: float,
    alpha: float | Schedule,
    epsilon: float | Schedule = 0.1,
    rng: np.random.Generator,
    Q0=None,
    max_steps: int | None = None,
    exploration: str = "epsilon",
    temperature: float | Schedule = 1.0,
    progress: bool = False,
    callback: Callable[[int, np.ndarray], object] | None = None,
) -> Learned:
    r"""Tabular expected SARSA: SARSA with the expectation over the next action.

    .. math:: Q(s, a) \leftarrow Q(s, a) + \alpha \left[r + \gamma \sum_{a'} \pi(a' \mid s')
              Q(s', a') - Q(s, a)\right]

    where :math:`\pi` is the behaviour policy (epsilon-greedy or softmax on the current
    ``Q``, with the exploration parameter of the current step). Less variance than SARSA.

    Parameters and return value as :func:`q_learning`.

    References
    ----------
    van Seijen, van Hasselt, Whiteson & Wiering (2009); Sutton & Barto (2018), section 6.6.
    """
    return _td_control(_EXPECTED, "expected_sarsa", env, n_episodes=n_episodes, gamma=gamma,
                       alpha=alpha, epsilon=epsilon, rng=rng, Q0=Q0, max_steps=max_steps,
                       exploration=exploration, temperature=temperature, progress=progress,
                       callback=callback)


def _td_control(kind, who, env, *, n_episodes, gamma, alpha, epsilon, rng, Q0, max_steps,
                exploration, temperature, progress, callback) -> Learned:
    # -- checks ------------------------------------------------------------------------------
    rng, n_episodes, gamma, alpha_s, exploration, x_s, cap, source = mf.control_setup(
        who, env, n_episodes=n_episodes, gamma=gamma, alpha=alpha, epsilon=epsilon, rng=rng,
        max_steps=max_steps, exploration=exploration, temperature=temperature,
        callback=callback, explorations=_EXPLORATION)
    S, A = source.n_states, source.n_actions
    Q = mf.initial_q(Q0, S, A).tolist()  # lists of Python floats: fast scalar access

    draw = mf.uniform_stream(rng).__next__
    choose = mf.make_chooser(A, exploration, draw)
    probs = mf.policy_probabilities
    alpha_per, x_per = alpha_s.per, x_s.per
    n_sa = [[0] * A for _ in range(S)] if alpha_per == "visit" else None
    n_s = [0] * S if x_per == "visit" else None
    history = mf.new_history(n_episodes)
    t = 0  # steps since the start of the run (the counter of per="step" schedules)

    for ep in mf.progress_iter(n_episodes, progress, who):
        env_ep = source.env(ep)
        step = env_ep.step
        s = source.reset(env_ep, rng)
        alpha_v = alpha_s(ep) if alpha_per == "episode" else 0.0
        x_ep = x_s(ep) if x_per == "episode" else 0.0
        G, n, terminated = 0.0, 0, False

        if kind == _SARSA:  # SARSA chooses its first action before the loop
            if x_per == "episode":
                x = x_ep
            elif x_per == "step":
                x = x_s(t)
            else:
                x = x_s(n_s[s])
                n_s[s] += 1
            a = choose(Q[s], x)
        while n < cap:
            if kind != _SARSA:  # choose a in s from the current Q
                if x_per == "episode":
                    x = x_ep
                elif x_per == "step":
                    x = x_s(t)
                else:
                    x = x_s(n_s[s])
                    n_s[s] += 1
                a = choose(Q[s], x)
            s2, r, terminated, truncated, _ = step(a)
            G += r
            n += 1
            row = Q[s]
            if alpha_per == "step":
                alpha_v = alpha_s(t)
            elif alpha_per == "visit":
                k = n_sa[s][a]
                alpha_v = alpha_s(k)
                n_sa[s][a] = k + 1
            t += 1
            # -- the target ------------------------------------------------------------------
            if terminated:
                target = r
            elif kind == _QL:
                target = r + gamma * max(Q[s2])
            elif kind == _SARSA:
                if x_per == "episode":
                    x = x_ep
                elif x_per == "step":
                    x = x_s(t)
                else:
                    x = x_s(n_s[s2])
                    n_s[s2] += 1
                a2 = choose(Q[s2], x)
                target = r + gamma * Q[s2][a2]
            else:  # expected SARSA under the behaviour policy in s2
                row2 = Q[s2]
                if x_per == "episode":
                    x2 = x_ep
                elif x_per == "step":
                    x2 = x_s(t)
                else:
                    x2 = x_s(n_s[s2])
                p = probs(row2, x2, exploration)
                target = r + gamma * sum(pi * q for pi, q in zip(p, row2, strict=True))
            row[a] += alpha_v * (target - row[a])
            if terminated or truncated:
                break
            s = s2
            if kind == _SARSA:
                a = a2
        history[ep] = (G, n, terminated)
        if callback is not None:
            callback(ep, np.array(Q, dtype=float))
    return Learned(np.array(Q, dtype=float), history)


# -------------------------------------------------------------------------------------------
# evaluation of a learned policy
# -------------------------------------------------------------------------------------------
def evaluate_policy(env, policy, *, n_episodes: int, rng: np.random.Generator,
                    max_steps: int | None = None) -> np.ndarray:
    """Run ``policy`` for ``n_episodes`` episodes, without learning; return their history.

    ``policy``: a deterministic (S,) policy of ints (e.g. ``learned.pi``), a stochastic
    (S, A) one, or a callable ``policy(s, rng) -> a``. The history is the learners'
    structured array (``return``, ``length``, ``terminated``); e.g. FrozenLake's success rate
    is ``history["return"].mean()``.
    """
    rng = ck.check_rng(rng, "evaluate_policy")
    n_episodes = ck.check_positive_int(n_episodes, "n_episodes")
    cap = mf.check_max_steps(max_steps)
    source = mf.EnvSource(env, "evaluate_policy")
    draw = mf.uniform_stream(rng).__next__
    act = mf.policy_sampler(policy, source.n_states, source.n_actions, draw, rng,
                            "evaluate_policy")
    history = mf.new_history(n_episodes)
    for ep in range(n_episodes):
        env_ep = source.env(ep)
        step = env_ep.step
        s = source.reset(env_ep, rng)
        G, n, terminated = 0.0, 0, False
        while n < cap:
            s, r, terminated, truncated, _ = step(act(s))
            G += r
            n += 1
            if terminated or truncated:
                break
        history[ep] = (G, n, terminated)
    return history


# -------------------------------------------------------------------------------------------
# Double Q-learning (maximization bias)
# -------------------------------------------------------------------------------------------
def double_q_update(Q1, Q2, s: int, a: int, r: float, s2: int, done: bool, *, alpha: float,
                    gamma: float, update_first: bool) -> tuple[np.ndarray, np.ndarray]:
    r"""One Double Q-learning update, returned as new tables ``(Q1, Q2)`` (inputs unchanged).

    With ``update_first`` (probability 1/2 in the learner):

    .. math:: Q_1(x, a) \leftarrow Q_1(x, a) + \alpha \left[r + \gamma\,
              Q_2\!\left(x', \arg\max_{a'} Q_1(x', a')\right) - Q_1(x, a)\right]

    otherwise the same with the roles of :math:`Q_1` and :math:`Q_2` exchanged. One table picks
    the action, the other values it, so the noise that makes :math:`\max_{a'} Q(x', a')` an
    over-estimate is not used twice. No bootstrap term when ``done``. The argmax takes the
    lowest index among ties (a tie does not change the target's expectation only when the tied
    entries of the other table agree; with random tie-breaking see :func:`double_q_learning`).
    ``Q1``, ``Q2`` (S, A) -> (S, A), (S, A).

    Sutton & Barto (2018), section 6.7, equation 6.10; van Hasselt (2010).
    """
    Q1, alpha, gamma = _check_update(Q1, s, a, alpha, gamma, "double_q_update")
    Q2 = np.array(Q2, dtype=float)
    if Q2.shape != Q1.shape:
        raise ValueError(f"double_q_update needs Q1 and Q2 of the same shape; got {Q1.shape} "
                         f"and {Q2.shape}")
    learner, critic = (Q1, Q2) if update_first else (Q2, Q1)
    target = float(r) if done else float(r) + gamma * critic[s2, int(learner[s2].argmax())]
    learner[s, a] += alpha * (target - learner[s, a])
    return Q1, Q2


def _scheduled(sched, ep_value, t, counts, key):
    """The value of a schedule for this step (per episode / step / visit)."""
    if sched.per == "episode":
        return ep_value
    if sched.per == "step":
        return sched(t)
    k = counts[key]
    counts[key] = k + 1
    return sched(k)


def double_q_learning(
    env,
    *,
    n_episodes: int,
    gamma: float,
    alpha: float | Schedule,
    epsilon: float | Schedule = 0.1,
    rng: np.random.Generator,
    Q0=None,
    max_steps: int | None = None,
    progress: bool = False,
    callback: Callable[[int, np.ndarray], object] | None = None,
) -> Learned:
    r"""Tabular Double Q-learning (Sutton & Barto's boxed algorithm, section 6.7).

    Two tables :math:`Q_1, Q_2`; the behaviour policy is epsilon-greedy on
    :math:`Q_1 + Q_2`; after each step a fair coin chooses which table is updated by
    :func:`double_q_update` (the other one evaluates the chosen table's greedy action, ties
    broken at random). Returns ``Learned((Q1 + Q2) / 2, history)``.

    Parameters as :func:`q_learning` (epsilon-greedy exploration only; ``Q0`` initialises
    both tables; ``callback(episode, Q)`` gets the average table).

    References
    ----------
    van Hasselt (2010), Double Q-learning; Sutton & Barto (2018), section 6.7 and figure 6.5
    (the maximization-bias example, :func:`rl101.envs.maximization_bias`).
    """
    who = "double_q_learning"
    rng, n_episodes, gamma, alpha_s, _, eps_s, cap, source = mf.control_setup(
        who, env, n_episodes=n_episodes, gamma=gamma, alpha=alpha, epsilon=epsilon, rng=rng,
        max_steps=max_steps, exploration="epsilon", temperature=1.0, callback=callback,
        explorations=("epsilon",))
    S, A = source.n_states, source.n_actions
    Q1 = mf.initial_q(Q0, S, A).tolist()
    Q2 = [row[:] for row in Q1]
    draw = mf.uniform_stream(rng).__next__
    choose = mf.make_chooser(A, "epsilon", draw)
    n_sa: dict = {}
    n_s: dict = {}
    history = mf.new_history(n_episodes)
    t = 0
    for ep in mf.progress_iter(n_episodes, progress, who):
        env_ep = source.env(ep)
        step = env_ep.step
        s = source.reset(env_ep, rng)
        alpha_ep = alpha_s(ep) if alpha_s.per == "episode" else 0.0
        eps_ep = eps_s(ep) if eps_s.per == "episode" else 0.0
        G, n, terminated = 0.0, 0, False
        while n < cap:
            if eps_s.per == "visit":
                n_s.setdefault(s, 0)
            x = _scheduled(eps_s, eps_ep, t, n_s, s)
            a = choose([q1 + q2 for q1, q2 in zip(Q1[s], Q2[s], strict=True)], x)
            s2, r, terminated, truncated, _ = step(a)
            G += r
            n += 1
            if alpha_s.per == "visit":
                n_sa.setdefault((s, a), 0)
            alpha_v = _scheduled(alpha_s, alpha_ep, t, n_sa, (s, a))
            t += 1
            learner, critic = (Q1, Q2) if draw() < 0.5 else (Q2, Q1)
            if terminated:
                target = r
            else:
                row = learner[s2]
                m = max(row)
                ties = [i for i, q in enumerate(row) if q == m]
                best = ties[0] if len(ties) == 1 else ties[int(draw() * len(ties))]
                target = r + gamma * critic[s2][best]
            learner[s][a] += alpha_v * (target - learner[s][a])
            if terminated or truncated:
                break
            s = s2
        history[ep] = (G, n, terminated)
        if callback is not None:
            callback(ep, (np.array(Q1) + np.array(Q2)) / 2)
    return Learned((np.array(Q1, dtype=float) + np.array(Q2, dtype=float)) / 2, history)


# -------------------------------------------------------------------------------------------
# exploration functions (the Lecture 13 deck) and regret
# -------------------------------------------------------------------------------------------
def exploration_function(u, n, *, k: float) -> np.ndarray:
    r"""The exploration function of the Lecture 13 deck, an optimistic value:

    .. math:: f(u, n) = u + \frac{k}{n + 1}

    for a value estimate :math:`u` tried :math:`n` times. The deck writes :math:`k / n`; we add
    one so that an action never tried (:math:`n = 0`) gets the finite bonus :math:`k` (the
    deck's version gives it :math:`+\infty`, "try everything once"). ``u`` and ``n``
    broadcast; ``k >= 0``.
    """
    k = ck.check_number(k, "k")
    if k < 0:
        raise ValueError(f"k must be >= 0; got {k}")
    n = np.asarray(n, dtype=float)
    if np.any(n < 0):
        raise ValueError("the visit counts n must be >= 0")
    return np.asarray(u, dtype=float) + k / (n + 1.0)


def q_update_explore(Q, N, s: int, a: int, r: float, s2: int, done: bool, *, alpha: float,
                     gamma: float, k: float) -> np.ndarray:
    r"""One Q-learning update with the exploration function (the Lecture 13 deck's "modified
    Q-update"), returned as a new table:

    .. math:: Q(x, a) \leftarrow Q(x, a) + \alpha \left[r + \gamma \max_{a'}
              f\!\left(Q(x', a'), N(x', a')\right) - Q(x, a)\right],
              \qquad f(u, n) = u + \frac{k}{n + 1}

    where :math:`N(x', a')` counts the earlier visits of the pair. The optimism of rarely
    tried actions flows back to the states that lead to them. No bootstrap term when
    ``done``. ``Q``, ``N`` (S, A) -> (S, A).
    """
    Q, alpha, gamma = _check_update(Q, s, a, alpha, gamma, "q_update_explore")
    N = np.asarray(N, dtype=float)
    if N.shape != Q.shape:
        raise ValueError(f"q_update_explore needs N of Q's shape {Q.shape}; got {N.shape}")
    if done:
        target = float(r)
    else:
        target = float(r) + gamma * float(exploration_function(Q[s2], N[s2], k=k).max())
    Q[s, a] += alpha * (target - Q[s, a])
    return Q


def q_learning_explore(
    env,
    *,
    n_episodes: int,
    gamma: float,
    alpha: float | Schedule,
    k: float,
    rng: np.random.Generator,
    epsilon: float | Schedule = 0.0,
    Q0=None,
    max_steps: int | None = None,
    callback: Callable[[int, np.ndarray], object] | None = None,
) -> Learned:
    r"""Q-learning driven by an exploration function (the Lecture 13 deck).

    The agent acts greedily on :math:`f(Q(x, \cdot), N(x, \cdot))` (epsilon-greedy on it when
    ``epsilon > 0``), counts :math:`N(x, a)`, and updates with :func:`q_update_explore`.
    Without random actions, it still tries every action: an untried action's optimistic
    value :math:`u + k` beats a tried one until its count grows. ``Q`` itself is returned (the
    bonus is not part of it).

    Parameters as :func:`q_learning`, plus ``k >= 0``, the size of the bonus (0: plain greedy
    Q-learning). Ties are broken at random.

    References
    ----------
    The Lecture 13 deck (exploration functions, "modified Q-update"); Sutton & Barto (2018),
    section 2.7 (upper-confidence-bound action selection, the same idea in bandits).
    """
    who = "q_learning_explore"
    rng, n_episodes, gamma, alpha_s, _, eps_s, cap, source = mf.control_setup(
        who, env, n_episodes=n_episodes, gamma=gamma, alpha=alpha, epsilon=epsilon, rng=rng,
        max_steps=max_steps, exploration="epsilon", temperature=1.0, callback=callback,
        explorations=("epsilon",))
    k = ck.check_number(k, "k")
    if k < 0:
        raise ValueError(f"{who}: k must be >= 0; got {k}")
    S, A = source.n_states, source.n_actions
    Q = mf.initial_q(Q0, S, A).tolist()
    N = [[0] * A for _ in range(S)]
    draw = mf.uniform_stream(rng).__next__
    choose = mf.make_chooser(A, "epsilon", draw)
    n_s: dict = {}
    n_sa: dict = {}
    history = mf.new_history(n_episodes)
    t = 0

    def optimistic(x: int) -> list[float]:
        return [q + k / (c + 1.0) for q, c in zip(Q[x], N[x], strict=True)]

    for ep in range(n_episodes):
        env_ep = source.env(ep)
        step = env_ep.step
        s = source.reset(env_ep, rng)
        alpha_ep = alpha_s(ep) if alpha_s.per == "episode" else 0.0
        eps_ep = eps_s(ep) if eps_s.per == "episode" else 0.0
        G, n, terminated = 0.0, 0, False
        while n < cap:
            if eps_s.per == "visit":
                n_s.setdefault(s, 0)
            a = choose(optimistic(s), _scheduled(eps_s, eps_ep, t, n_s, s))
            s2, r, terminated, truncated, _ = step(a)
            G += r
            n += 1
            if alpha_s.per == "visit":
                n_sa.setdefault((s, a), 0)
            alpha_v = _scheduled(alpha_s, alpha_ep, t, n_sa, (s, a))
            t += 1
            target = r if terminated else r + gamma * max(optimistic(s2))
            Q[s][a] += alpha_v * (target - Q[s][a])
            N[s][a] += 1
            if terminated or truncated:
                break
            s = s2
        history[ep] = (G, n, terminated)
        if callback is not None:
            callback(ep, np.array(Q, dtype=float))
    return Learned(np.array(Q, dtype=float), history)


def cumulative_regret(history, optimum: float) -> np.ndarray:
    r"""The regret of a learner after each episode,

    .. math:: \mathrm{Regret}(K) = \sum_{k=1}^{K} \left(\zeta^* - \zeta_k\right),

    the return the optimal policy would have collected (``optimum``, e.g. :math:`V^*(x_0)`)
    minus what the learner collected while learning: the "online loss" of learning by acting.
    ``history`` is a learner's history (uses ``history["return"]``) or an array of returns
    (n_episodes,); returns (n_episodes,).
    """
    h = np.asarray(history)
    returns = h["return"] if h.dtype.names else h.astype(float)
    if returns.ndim != 1:
        raise ValueError(f"cumulative_regret needs one return per episode; got {returns.shape}")
    optimum = ck.check_number(optimum, "optimum")
    return np.cumsum(optimum - returns)
