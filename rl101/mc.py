r"""Monte Carlo policy evaluation: averages of sampled returns.

Two settings, as in the lectures:

* **with a simulator** (the SCOOL deck): :func:`mc_policy_evaluation` runs ``n_episodes``
  rollouts of the policy from every start state and averages their discounted returns;
* **from recorded episodes** (Sutton & Barto, section 5.1): :func:`first_visit_mc` and
  :func:`every_visit_mc` average, for each state, the returns that follow its visits in a batch
  of episodes, for instance those drawn by :func:`sample_episodes`.

Sampling is vectorised: all rollouts advance together, one numpy step per time step. The next
state of a state-action pair is drawn by inverse CDF on the nonzero entries of the
``(S * A, S)`` transition matrix, so dense and sparse MDPs share one code path.

Learning from interaction with an environment (chapter 4): :func:`constant_alpha_mc`
(Sutton & Barto's equation 6.1) and :func:`mc_control` (Monte Carlo control with or without
exploring starts, sections 5.3-5.4), which returns :class:`rl101.control.Learned`.

Randomness comes only from the ``rng`` argument (a ``numpy.random.Generator``): the same seed
gives the same output.

Reference: Sutton & Barto (2018), sections 5.1-5.2; Bertsekas & Tsitsiklis (1996), section 5.2;
the SCOOL deck (Monte Carlo estimation of a policy's value).
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence

import numpy as np

from rl101 import _checks as ck
from rl101._records import Episode
from rl101.dp import non_terminating_states
from rl101.envs.tabular import TabularEnv
from rl101.mdp import MDP, as_policy_matrix

__all__ = [
    "Episode",
    "constant_alpha_mc",
    "discounted_returns",
    "every_visit_mc",
    "first_visit_mc",
    "mc_control",
    "mc_control_update",
    "mc_policy_evaluation",
    "sample_episodes",
]


# -------------------------------------------------------------------------------------------
# the simulator shared by the rollout estimator and the episode sampler
# -------------------------------------------------------------------------------------------
class _Simulator:
    """Vectorised sampling of ``a ~ pi(x, .)``, ``x' ~ P(x, a, .)`` and the transition reward.

    The nonzero entries of ``P`` (S * A, S) are kept in CSR order. Row ``i`` gets the keys
    ``i + F_i(j)``, with ``F_i`` the within-row cumulative probability, so the keys of all rows
    form one sorted array and a single ``searchsorted`` of ``i + u`` (``u ~ U[0, 1)``) draws the
    next state of many pairs at once.
    """

    def __init__(self, mdp: MDP, policy) -> None:
        S, A = mdp.shape
        self.A = A
        out = mdp.outcomes  # the MDP's cached outcome table
        self.keys = out.row + out.cum  # each row's last key is exactly i + 1
        self.indptr = out.indptr
        self.next_state = out.next_state
        # reward of each stored transition: R(x, a, x') when the MDP has it, else r(x, a)
        self.reward = out.reward

        self.policy = as_policy_matrix(policy, S, A)
        # deterministic (one action per row): no action noise, fewer random draws
        if np.all(np.count_nonzero(self.policy, axis=1) == 1):
            self.pi = self.policy.argmax(axis=1)
            self.cum_policy = None
        else:
            self.pi = None
            self.cum_policy = np.cumsum(self.policy, axis=1)
            self.cum_policy[:, -1] = 1.0

    def step(self, x: np.ndarray, rng: np.random.Generator):
        """One transition from each state in ``x`` (n,): returns ``(a, x_next, reward)``."""
        if self.pi is not None:
            a = self.pi[x]
        else:
            u = rng.random(len(x))
            a = (self.cum_policy[x] <= u[:, None]).sum(axis=1)
            np.minimum(a, self.A - 1, out=a)
        rows = x * self.A + a
        k = np.searchsorted(self.keys, rows + rng.random(len(x)), side="right")
        np.clip(k, self.indptr[rows], self.indptr[rows + 1] - 1, out=k)
        return a, self.next_state[k], self.reward[k]


def _check_terminates_from(mdp: MDP, policy, starts: np.ndarray, what: str) -> None:
    """Raise unless, under ``policy``, every state reachable from ``starts`` can reach a
    terminal state (in a finite chain: termination with probability one)."""
    if not mdp.terminal.any():
        raise ValueError(f"gamma = 1 with no terminal state: the returns never end; {what}")
    stuck = non_terminating_states(mdp, mdp.policy_matrix(policy)[0], starts)
    if len(stuck):
        s = int(stuck[0])
        raise ValueError(
            f"gamma = 1 and this policy can reach state {s} ({mdp.states[s]!r}), from which no "
            f"terminal state is reachable, so its episodes never end; {what}"
        )


def _state_indices(mdp: MDP, states) -> np.ndarray:
    if states is None:
        return np.flatnonzero(~mdp.terminal)
    arr = np.atleast_1d(np.asarray(states))
    if arr.ndim != 1 or not np.issubdtype(arr.dtype, np.integer):
        raise ValueError(f"states must be a 1-d array of state indices; got {states!r}")
    if np.any((arr < 0) | (arr >= mdp.n_states)):
        raise ValueError(f"states must lie in 0..{mdp.n_states - 1}; got {arr.tolist()}")
    return np.unique(arr)


# -------------------------------------------------------------------------------------------
# rollout estimator (the SCOOL deck)
# -------------------------------------------------------------------------------------------
def mc_policy_evaluation(
    mdp: MDP,
    policy,
    *,
    n_episodes: int,
    rng: np.random.Generator,
    states=None,
    horizon: int | None = None,
    tol: float = 1e-6,
    return_std: bool = False,
):
    r"""Estimate :math:`V^\pi` by averaging discounted returns of rollouts from each state.

    For each start state :math:`x`, run ``n_episodes`` independent rollouts
    :math:`x_0 = x,\ a_t \sim \pi(x_t, \cdot),\ x_{t+1} \sim P(x_t, a_t, \cdot)` and average

    .. math:: \hat V(x) = \frac{1}{n} \sum_{i=1}^{n} \sum_{t=0}^{T_i - 1} \gamma^t r^{(i)}_t,

    where a rollout stops at a terminal state, once :math:`\gamma^t <` ``tol`` (the neglected
    tail is at most :math:`\epsilon R_{\max} / (1 - \gamma)`), or after ``horizon`` steps.
    The reward of a step is the transition reward :math:`R(x, a, x')` when the MDP stores one,
    else :math:`r(x, a)` (same expectation).

    All ``len(states) * n_episodes`` rollouts advance together (vectorised).

    Parameters
    ----------
    mdp : MDP
    policy : ndarray (S, A) stochastic or (S,) ints
    n_episodes : int
        Rollouts per start state, at least 1.
    rng : numpy.random.Generator
        The only source of randomness.
    states : array-like of ints, optional
        Start states to estimate; default every non-terminal state.
    horizon : int, optional
        Maximal rollout length. Required when ``gamma = 1`` and the policy can fail to
        terminate from a start state (otherwise a ``ValueError``).
    tol : float
        Truncation threshold on :math:`\gamma^t`, positive; ignored when ``gamma = 1``
        (the library's one name for a stopping tolerance; it was ``eps`` before).
    return_std : bool
        Also return the standard error of each estimate,
        :math:`\hat\sigma(x) / \sqrt{n}` (sample standard deviation, NaN when ``n = 1``).
        (A flag that changes the return type: kept because chapter 2 relies on it; new
        functions return a NamedTuple instead.)

    Returns
    -------
    V : ndarray (S,)
        Estimates for the start states, 0 for terminal states, NaN for the other states when
        ``states`` is a subset.
    se : ndarray (S,), only with ``return_std=True``
        Standard errors, with the same conventions (0 on terminal states).

    Reference: the SCOOL deck; Sutton & Barto (2018), section 5.1.
    """
    ck.check_mdp(mdp, "mc_policy_evaluation")
    n = ck.check_positive_int(n_episodes, "n_episodes")
    ck.check_rng(rng, "mc_policy_evaluation")
    if horizon is not None:
        horizon = ck.check_positive_int(horizon, "horizon")
    tol = ck.check_positive(tol, "tol")
    starts = _state_indices(mdp, states)
    sim = _Simulator(mdp, policy)  # validates the policy
    gamma = mdp.gamma
    if gamma == 1 and horizon is None:
        _check_terminates_from(mdp, sim.policy, starts, "pass a horizon")

    x = np.repeat(starts, n)  # rollouts grouped by start state
    G = np.zeros(len(x))
    alive = np.flatnonzero(~mdp.terminal[x])
    discount, t = 1.0, 0
    while alive.size and discount >= tol and (horizon is None or t < horizon):
        _, x_next, reward = sim.step(x[alive], rng)
        G[alive] += discount * reward
        x[alive] = x_next
        alive = alive[~mdp.terminal[x_next]]
        discount *= gamma
        t += 1

    returns = G.reshape(len(starts), n)
    V = np.full(mdp.n_states, np.nan)
    V[mdp.terminal] = 0.0
    V[starts] = returns.mean(axis=1)
    if not return_std:
        return V
    se = np.full(mdp.n_states, np.nan)
    se[mdp.terminal] = 0.0
    if n > 1:
        se[starts] = returns.std(axis=1, ddof=1) / np.sqrt(n)
    se[starts[mdp.terminal[starts]]] = 0.0
    return V, se


# -------------------------------------------------------------------------------------------
# recorded episodes
# -------------------------------------------------------------------------------------------
def sample_episodes(
    mdp: MDP,
    policy,
    *,
    n_episodes: int,
    rng: np.random.Generator,
    start=None,
    max_steps: int | None = 1000,
) -> list[Episode]:
    r"""Draw episodes of ``policy`` in ``mdp``: :math:`x_0, a_0, r_1, x_1, \dots, x_T`.

    Each episode starts in ``start`` (a state index), or from a distribution over states
    (``start`` an (S,) probability vector; default ``mdp.initial``), and runs until a terminal
    state or ``max_steps`` transitions. Episodes are simulated together (vectorised).

    Parameters
    ----------
    mdp : MDP
    policy : ndarray (S, A) stochastic or (S,) ints
    n_episodes : int
    rng : numpy.random.Generator
    start : int or array-like (S,), optional
    max_steps : int or None
        Cut-off. ``None`` runs to termination, which must then happen with probability one
        from every reachable state (otherwise a ``ValueError``).

    Returns
    -------
    list of Episode
        ``Episode(states (T + 1,), actions (T,), rewards (T,), terminated)``; ``states[-1]``
        is terminal (``terminated=True``) unless the episode was cut off
        (``len(actions) == max_steps``).

    Reference: Sutton & Barto (2018), section 5.1 (generating episodes).
    """
    ck.check_mdp(mdp, "sample_episodes")
    n = ck.check_positive_int(n_episodes, "n_episodes")
    ck.check_rng(rng, "sample_episodes")
    if max_steps is not None:
        max_steps = ck.check_positive_int(max_steps, "max_steps")
    S = mdp.n_states
    sim = _Simulator(mdp, policy)

    if start is None or np.ndim(start) == 1:
        dist = mdp.initial if start is None else ck.check_prob_vector(
            start, S, "start (a state index or a probability vector)")
        cdf = np.cumsum(dist)
        x = np.minimum(np.searchsorted(cdf / cdf[-1], rng.random(n), side="right"), S - 1)
        possible = np.flatnonzero(dist > 0)
    else:
        start = ck.check_index(start, S, "start (a state index or a probability vector)")
        x = np.full(n, start)
        possible = np.array([int(start)])
    if max_steps is None:
        _check_terminates_from(mdp, sim.policy, possible, "pass max_steps")

    log_id, log_x, log_a, log_r = [], [], [], []
    alive = np.flatnonzero(~mdp.terminal[x])
    t = 0
    while alive.size and (max_steps is None or t < max_steps):
        a, x_next, reward = sim.step(x[alive], rng)
        log_id.append(alive)
        log_x.append(x[alive])
        log_a.append(a)
        log_r.append(reward)
        x[alive] = x_next
        alive = alive[~mdp.terminal[x_next]]
        t += 1

    if log_id:
        ids = np.concatenate(log_id)
        order = np.argsort(ids, kind="stable")  # by episode, time order kept within each
        xs, as_, rs = (np.concatenate(v)[order] for v in (log_x, log_a, log_r))
        lengths = np.bincount(ids, minlength=n)
    else:
        xs = as_ = np.zeros(0, dtype=np.intp)
        rs = np.zeros(0)
        lengths = np.zeros(n, dtype=np.intp)
    bounds = np.concatenate([[0], np.cumsum(lengths)])
    episodes = []
    for i in range(n):
        b, e = bounds[i], bounds[i + 1]
        episodes.append(
            Episode(
                states=np.append(xs[b:e], x[i]).astype(np.intp),
                actions=as_[b:e].astype(np.intp),
                rewards=rs[b:e].astype(float),
                terminated=bool(mdp.terminal[x[i]]),
            )
        )
    return episodes


def discounted_returns(rewards, gamma: float) -> np.ndarray:
    r"""The return after each step: :math:`G_t = \sum_{k \ge 0} \gamma^k r_{t+k}` (T,) -> (T,).

    Computed backwards, :math:`G_t = r_t + \gamma G_{t+1}`, as a linear filter.
    """
    # imported here, not with the module: scipy.signal costs ~1.4 s of CPU to import, and
    # every grading kernel and book page that imports rl101.mc would pay it
    from scipy.signal import lfilter

    rewards = np.asarray(rewards, dtype=float)
    if rewards.size == 0:
        return np.zeros(0)
    return lfilter([1.0], [1.0, -gamma], rewards[::-1])[::-1].copy()


def _episode_arrays(ep, n_states: int, i: int) -> tuple[np.ndarray, np.ndarray]:
    """``(states (T,), rewards (T,))`` of an Episode or of a sequence of (s, a, r) triples."""
    if hasattr(ep, "states") and hasattr(ep, "rewards"):
        rewards = np.asarray(ep.rewards, dtype=float).ravel()
        states = np.asarray(ep.states).ravel()
        if len(states) not in (len(rewards), len(rewards) + 1):
            raise ValueError(
                f"episode {i}: {len(states)} states for {len(rewards)} rewards (expected T or "
                "T + 1 states for T rewards)"
            )
        states = states[: len(rewards)]
    else:
        arr = np.asarray(ep, dtype=float)
        if arr.size == 0:
            return np.zeros(0, dtype=np.intp), np.zeros(0)
        if arr.ndim != 2 or arr.shape[1] != 3:
            raise ValueError(
                f"episode {i} must be an Episode or a sequence of (s, a, r) triples; got shape "
                f"{arr.shape}"
            )
        states, rewards = arr[:, 0], arr[:, 2]
    if not np.all(np.isfinite(rewards)):
        raise ValueError(f"episode {i} has a NaN or infinite reward")
    if len(states) and (np.any(states != np.round(states)) or states.min() < 0
                        or states.max() >= n_states):
        raise ValueError(f"episode {i} has a state outside 0..{n_states - 1}")
    return states.astype(np.intp), rewards


def _mc_from_episodes(episodes, n_states, gamma, default, first_visit: bool) -> np.ndarray:
    n_states = ck.check_positive_int(n_states, "n_states")
    gamma = ck.check_gamma(gamma)
    if isinstance(episodes, Episode):
        raise TypeError("pass a list of episodes, not a single Episode")
    total = np.zeros(n_states)
    count = np.zeros(n_states)
    for i, ep in enumerate(episodes):
        states, rewards = _episode_arrays(ep, n_states, i)
        if len(states) == 0:
            continue
        G = discounted_returns(rewards, gamma)
        if first_visit:
            states, first = np.unique(states, return_index=True)
            G = G[first]
        total += np.bincount(states, weights=G, minlength=n_states)
        count += np.bincount(states, minlength=n_states)
    V = np.full(n_states, float(default))
    seen = count > 0
    V[seen] = total[seen] / count[seen]
    return V


def first_visit_mc(
    episodes: Iterable[Episode | Sequence[tuple[int, int, float]]],
    n_states: int,
    *,
    gamma: float,
    default: float = np.nan,
) -> np.ndarray:
    r"""First-visit Monte Carlo evaluation from a batch of recorded episodes.

    For each state :math:`x`, average the returns :math:`G_t = \sum_{k \ge 0} \gamma^k r_{t+k}`
    that follow the *first* visit :math:`t` to :math:`x` in each episode that visits it
    (an unbiased estimate of :math:`V^\pi(x)` for complete episodes).

    Parameters
    ----------
    episodes : iterable
        Each an :class:`Episode` (or any object with ``states`` and ``rewards``; a final state
        after the last reward is ignored) or a sequence of ``(s, a, r)`` triples, ``r`` earned
        by taking ``a`` in ``s``. Truncated episodes give truncated (biased) returns.
    n_states : int
        ``S``, the length of the output.
    gamma : float
        Discount factor in [0, 1].
    default : float
        Value reported for states that no episode visits (NaN by default, so "no data" cannot
        be mistaken for a value; terminal states are never visited and get it too).

    Returns
    -------
    V : ndarray (S,)

    Reference: Sutton & Barto (2018), section 5.1 (first-visit MC prediction).
    """
    return _mc_from_episodes(episodes, n_states, gamma, default, first_visit=True)


def every_visit_mc(
    episodes: Iterable[Episode | Sequence[tuple[int, int, float]]],
    n_states: int,
    *,
    gamma: float,
    default: float = np.nan,
) -> np.ndarray:
    r"""Every-visit Monte Carlo evaluation: like :func:`first_visit_mc`, averaging the returns
    after *every* visit to each state (biased for finitely many episodes, but consistent).

    Reference: Sutton & Barto (2018), section 5.1; Singh & Sutton (1996).
    """
    return _mc_from_episodes(episodes, n_states, gamma, default, first_visit=False)


# -------------------------------------------------------------------------------------------
# learning from interaction: constant-alpha MC and Monte Carlo control (environments)
# -------------------------------------------------------------------------------------------
def _episode_returns(rewards: list[float], gamma: float) -> list[float]:
    """:math:`G_t = r_t + \\gamma G_{t+1}`, backwards, for a list of rewards."""
    G, out = 0.0, [0.0] * len(rewards)
    for t in range(len(rewards) - 1, -1, -1):
        G = rewards[t] + gamma * G
        out[t] = G
    return out


def _first_visits(keys: list) -> list[bool]:
    """Whether each entry of ``keys`` is its first occurrence."""
    seen: set = set()
    first = []
    for k in keys:
        first.append(k not in seen)
        seen.add(k)
    return first


def constant_alpha_mc(
    env,
    policy,
    *,
    n_episodes: int,
    gamma: float,
    alpha: float,
    rng: np.random.Generator,
    V0=None,
    first_visit: bool = False,
    max_steps: int | None = None,
    callback=None,
) -> np.ndarray:
    r"""Constant-:math:`\alpha` Monte Carlo evaluation of a fixed policy (every-visit by
    default).

    At the end of each episode, for every step :math:`t` (or only the first visit of each
    state with ``first_visit=True``), in time order:

    .. math:: V(x_t) \leftarrow V(x_t) + \alpha \left[\zeta_t - V(x_t)\right], \qquad
              \zeta_t = r_t + \gamma r_{t+1} + \gamma^2 r_{t+2} + \cdots

    (Sutton & Barto write :math:`G_t` for the return :math:`\zeta_t`). It waits for the end of
    the episode; a truncated episode (``max_steps``, time limit) gives truncated returns.

    Parameters and return value as :func:`rl101.td.td0` (``alpha`` a number in [0, 1]);
    ``callback(episode, V)`` gets a copy of ``V`` (S,) after each episode.

    Reference: Sutton & Barto (2018), equation 6.1 and example 6.2.
    """
    from rl101 import _modelfree as mf

    rng = ck.check_rng(rng, "constant_alpha_mc")
    n_episodes = ck.check_positive_int(n_episodes, "n_episodes", "constant_alpha_mc")
    gamma = ck.check_gamma(gamma, "constant_alpha_mc")
    alpha = ck.check_unit(alpha, "alpha")
    cap = mf.check_max_steps(max_steps)
    ck.check_callable(callback, "callback", "constant_alpha_mc")
    source = mf.EnvSource(env, "constant_alpha_mc")
    S, A = source.n_states, source.n_actions
    V = mf.initial_v(V0, S).tolist()
    draw = mf.uniform_stream(rng).__next__
    act = mf.policy_sampler(policy, S, A, draw, rng, "constant_alpha_mc")
    for ep in range(n_episodes):
        env_ep = source.env(ep)
        step = env_ep.step
        s = source.reset(env_ep, rng)
        states, rewards = [], []
        while len(rewards) < cap:
            s2, r, terminated, truncated, _ = step(act(s))
            states.append(s)
            rewards.append(float(r))
            if terminated or truncated:
                break
            s = s2
        returns = _episode_returns(rewards, gamma)
        use = _first_visits(states) if first_visit else [True] * len(states)
        for x, G, u in zip(states, returns, use, strict=True):
            if u:
                V[x] += alpha * (G - V[x])
        if callback is not None:
            callback(ep, np.array(V, dtype=float))
    return np.array(V, dtype=float)


def mc_control(
    env,
    *,
    n_episodes: int,
    gamma: float,
    epsilon=0.1,
    rng: np.random.Generator,
    exploring_starts: bool = False,
    first_visit: bool = True,
    alpha: float | None = None,
    Q0=None,
    max_steps: int | None = None,
    callback=None,
):
    r"""Monte Carlo control: generalized policy iteration with returns of whole episodes.

    Each episode follows the epsilon-greedy policy of the current ``Q`` (greedy ties broken at
    random); at its end, for each step :math:`t` (the first visit of each pair
    :math:`(x_t, a_t)` with ``first_visit=True``),

    .. math:: N(x_t, a_t) \leftarrow N(x_t, a_t) + 1, \qquad
              Q(x_t, a_t) \leftarrow Q(x_t, a_t) + \frac{1}{N(x_t, a_t)}
              \left[\zeta_t - Q(x_t, a_t)\right]

    (the sample average of the returns; a constant step ``alpha`` instead when given), and the
    next episode acts on the improved ``Q``: evaluation and improvement alternate episode by
    episode.

    * ``exploring_starts=True`` (Sutton & Barto's *Monte Carlo ES*, section 5.3; the Aguzzi
      deck's "with exploring starts"): each episode starts from a pair :math:`(x_0, a_0)`
      drawn uniformly among the non-terminal states and all actions, then follows the policy;
      usually with ``epsilon=0`` (a greedy policy). It needs an environment that can be put
      in any state: one of rl101's tabular envs (``env.unwrapped`` a
      :class:`~rl101.envs.TabularEnv`).
    * without exploring starts (section 5.4), exploration comes from ``epsilon > 0``: the
      policy is epsilon-soft, and epsilon-greedy improvement is an improvement among
      epsilon-soft policies (the epsilon-greedy policy-improvement theorem). With ``epsilon``
      a schedule decaying to 0 (e.g. :math:`1/k`, GLIE) it converges to :math:`Q^*`.

    A policy that never reaches a terminal state (a greedy agent pushing against a wall) runs
    until ``max_steps`` or the environment's time limit: the episode is truncated and its
    returns are those of the steps taken (biased); Monte Carlo control cannot improve the
    policy before the episode ends, which is why TD control is preferred on such tasks
    (Sutton & Barto, example 6.5).

    Parameters
    ----------
    env : gymnasium.Env or callable
        Discrete observation and action spaces (or a callable ``episode -> env``).
    n_episodes : int
    gamma : float
        Discount in [0, 1].
    epsilon : float or Schedule
        Exploration of the behaviour policy (a schedule of the episode, step or visit count,
        :mod:`rl101.schedules`).
    rng : numpy.random.Generator
        The only source of randomness.
    exploring_starts : bool
        Draw the first state-action pair of each episode uniformly.
    first_visit : bool
        First-visit (default) or every-visit averaging.
    alpha : float, optional
        Constant step size instead of the sample average.
    Q0 : float or ndarray (S, A), optional
        Initial values (default 0).
    max_steps : int, optional
        Cut-off of an episode (default: the env's time limit; safety net 100 000).
    callback : callable, optional
        ``callback(episode, Q)`` after each episode, with a copy of ``Q`` (S, A).

    Returns
    -------
    rl101.control.Learned
        ``Q`` (S, A) and ``history`` (n_episodes,) with ``return``, ``length``,
        ``terminated``.

    References
    ----------
    Sutton & Barto (2018), sections 5.3 (Monte Carlo ES) and 5.4 (on-policy first-visit MC
    control for epsilon-soft policies); Singh, Jaakkola, Littman & Szepesvari (2000), GLIE;
    the Aguzzi deck (Monte Carlo with and without exploring starts).
    """
    from rl101 import _modelfree as mf
    from rl101.control import Learned

    who = "mc_control"
    rng = ck.check_rng(rng, who)
    n_episodes = ck.check_positive_int(n_episodes, "n_episodes", who)
    gamma = ck.check_gamma(gamma, who)
    eps_s = mf.epsilon_schedule(epsilon)
    if alpha is not None:
        alpha = ck.check_unit(alpha, "alpha")
    cap = mf.check_max_steps(max_steps)
    ck.check_callable(callback, "callback", who)
    source = mf.EnvSource(env, who)
    S, A = source.n_states, source.n_actions
    Q = mf.initial_q(Q0, S, A).tolist()
    N = [[0] * A for _ in range(S)]
    n_s = [0] * S
    draw = mf.uniform_stream(rng).__next__
    choose = mf.make_chooser(A, "epsilon", draw)
    history = mf.new_history(n_episodes)
    t_all = 0
    for ep in range(n_episodes):
        env_ep = source.env(ep)
        step = env_ep.step
        s = source.reset(env_ep, rng)
        a0 = None
        if exploring_starts:
            base = env_ep.unwrapped
            if not isinstance(base, TabularEnv):
                raise TypeError(
                    f"{who}: exploring_starts=True needs an environment that can be put in "
                    f"any state (rl101's TabularEnv); got {type(base).__name__}")
            live = np.flatnonzero(~base.mdp.terminal)
            s = int(live[int(draw() * len(live))])
            base.s = s
            a0 = int(draw() * A)
        eps_ep = eps_s(ep) if eps_s.per == "episode" else 0.0
        pairs, rewards = [], []
        terminated = False
        while len(rewards) < cap:
            if a0 is not None:
                a, a0 = a0, None
            else:
                if eps_s.per == "episode":
                    x = eps_ep
                elif eps_s.per == "step":
                    x = eps_s(t_all)
                else:
                    x = eps_s(n_s[s])
                    n_s[s] += 1
                a = choose(Q[s], x)
            s2, r, terminated, truncated, _ = step(a)
            pairs.append((s, a))
            rewards.append(float(r))
            t_all += 1
            if terminated or truncated:
                break
            s = s2
        returns = _episode_returns(rewards, gamma)
        use = _first_visits(pairs) if first_visit else [True] * len(pairs)
        for (x, a), G, u in zip(pairs, returns, use, strict=True):
            if u:
                N[x][a] += 1
                step_size = alpha if alpha is not None else 1.0 / N[x][a]
                Q[x][a] += step_size * (G - Q[x][a])
        history[ep] = (sum(rewards), len(rewards), terminated)
        if callback is not None:
            callback(ep, np.array(Q, dtype=float))
    return Learned(np.array(Q, dtype=float), history)


def mc_control_update(Q, N, episode, *, gamma: float, first_visit: bool = True,
                      alpha: float | None = None):
    r"""The Monte Carlo control update of one finished episode, returned as new ``(Q, N)``.

    Working backwards, :math:`\zeta \leftarrow r_t + \gamma \zeta`; at each step kept (the
    first visit of the pair :math:`(x_t, a_t)` with ``first_visit=True``, every step
    otherwise):

    .. math:: N(x_t, a_t) \leftarrow N(x_t, a_t) + 1, \qquad
              Q(x_t, a_t) \leftarrow Q(x_t, a_t) + \frac{1}{N(x_t, a_t)}
              \left[\zeta_t - Q(x_t, a_t)\right]

    (a constant step ``alpha`` instead of :math:`1/N` when given). Steps are applied in time
    order, as :func:`mc_control` does. ``Q`` (S, A) floats, ``N`` (S, A) counts, ``episode`` a
    sequence of ``(s, a, r)`` triples (``r`` earned by taking ``a`` in ``s``); returns
    ``(Q, N)``, new arrays (S, A).

    Sutton & Barto (2018), sections 5.3-5.4 (the boxed algorithms' inner loop).
    """
    Q = np.array(Q, dtype=float)
    N = np.array(N, dtype=float)
    if Q.ndim != 2 or N.shape != Q.shape:
        raise ValueError(f"mc_control_update needs Q and N of the same shape (S, A); got "
                         f"{Q.shape} and {N.shape}")
    gamma = ck.check_gamma(gamma, "mc_control_update")
    if alpha is not None:
        alpha = ck.check_unit(alpha, "alpha")
    steps = [(int(s), int(a), float(r)) for s, a, r in episode]
    S, A = Q.shape
    for s, a, _ in steps:
        ck.check_index(s, S, "s", "mc_control_update")
        ck.check_index(a, A, "a", "mc_control_update")
    returns = _episode_returns([r for _, _, r in steps], gamma)
    pairs = [(s, a) for s, a, _ in steps]
    use = _first_visits(pairs) if first_visit else [True] * len(pairs)
    for (s, a), G, u in zip(pairs, returns, use, strict=True):
        if u:
            N[s, a] += 1
            Q[s, a] += (alpha if alpha is not None else 1.0 / N[s, a]) * (G - Q[s, a])
    return Q, N
