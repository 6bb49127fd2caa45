r"""Learning the value of a policy from experience: TD(0), model-based learning from observed
episodes, and the sample-based policy evaluation that motivates TD.

* :func:`td0` -- temporal-difference policy evaluation in a Gymnasium environment;
  :func:`td0_update` is its single update (a pure function, for the worked examples).
* :func:`model_based` / :func:`model_based_mdp` -- the Lecture 13 deck's "simple empirical model
  learning": count the outcomes of each :math:`(s, a)`, normalise them into
  :math:`\hat T(s, a, s')`, record :math:`\hat R(s, a, s')`, and solve the learned MDP with
  :mod:`rl101.dp` "as if the learned model were correct".
* :func:`sample_based_evaluation` -- the deck's "sample-based policy evaluation": iterative
  policy evaluation whose expectation over :math:`s'` is replaced by an average of ``n``
  sampled outcomes. It needs a simulator that can be put in any state (we draw from an
  :class:`~rl101.mdp.MDP`), which is exactly what TD does without.
* :func:`record_episodes` -- run a policy and record its episodes (:class:`Episode`, the
  record type of :mod:`rl101.mc` too); :func:`collect_episodes` gives the same as lists of
  transitions ``(s, a, r, s2, terminated)``. Both feed :func:`model_based`.

References: Sutton (1988); Sutton & Barto (2018), sections 6.1-6.3 (TD prediction, the random
walk of example 6.2) and 8.1 (models); the Lecture 13 deck (after Klein & Abbeel's
CS188): model-based learning, sample-based policy evaluation, TD learning.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable, Sequence
from typing import Any

import numpy as np

from rl101 import _checks as ck
from rl101 import _modelfree as mf
from rl101._records import Episode
from rl101.mdp import MDP, as_policy_matrix
from rl101.schedules import Schedule

__all__ = [
    "Episode",
    "collect_episodes",
    "model_based",
    "model_based_mdp",
    "record_episodes",
    "sample_based_evaluation",
    "td0",
    "td0_update",
]

# -------------------------------------------------------------------------------------------
# TD(0)
# -------------------------------------------------------------------------------------------
def td0_update(V, s: int, r: float, s2: int, done: bool, *, alpha: float,
               gamma: float) -> np.ndarray:
    r"""One TD(0) update, returned as a new vector (``V`` is not modified).

    .. math:: V(s) \leftarrow V(s) + \alpha \left[r + \gamma V(s') - V(s)\right]
              = (1 - \alpha) V(s) + \alpha \underbrace{\left[r + \gamma V(s')\right]}_{sample}

    without the :math:`\gamma V(s')` term when ``done`` (``s2`` terminal). ``V`` (S,) -> (S,).

    The Lecture 13 deck's example (:math:`\gamma = 1`, :math:`\alpha = 1/2`, after CS188): with
    :math:`V(B) = 0`, :math:`V(C) = 0`, :math:`V(D) = 8`, the transition ``B, east, C, -2``
    gives :math:`V(B) = -1`, then ``C, east, D, -2`` gives :math:`V(C) = 3`.

    Sutton & Barto (2018), equation 6.2.
    """
    V = np.array(V, dtype=float)
    if V.ndim != 1:
        raise ValueError(f"td0_update needs V of shape (S,); got {V.shape}")
    ck.check_index(s, V.size, "s", "td0_update")
    ck.check_index(s2, V.size, "s2", "td0_update")
    alpha = ck.check_unit(alpha, "alpha")
    gamma = ck.check_unit(gamma, "gamma")
    target = float(r) if done else float(r) + gamma * V[s2]
    V[s] += alpha * (target - V[s])
    return V


def td0(
    env,
    policy,
    *,
    n_episodes: int,
    gamma: float,
    alpha: float | Schedule,
    rng: np.random.Generator,
    V0=None,
    max_steps: int | None = None,
    callback: Callable[[int, np.ndarray], object] | None = None,
) -> np.ndarray:
    r"""TD(0) evaluation of a fixed policy from experience.

    After every transition :math:`s \xrightarrow{a \sim \pi(s)} (r, s')`:

    .. math:: V(s) \leftarrow V(s) + \alpha \left[r + \gamma V(s') - V(s)\right]

    (no :math:`\gamma V(s')` term when :math:`s'` is terminal, so terminal states keep their
    initial value, 0 by default).

    Parameters
    ----------
    env : gymnasium.Env or callable
        Discrete observation and action spaces; or a callable ``episode -> env``.
    policy : ndarray (S, A) or (S,), or callable
        A stochastic policy (rows sum to one), a deterministic one (ints), or a function
        ``policy(s, rng) -> a``.
    n_episodes : int
    gamma : float
        Discount factor in [0, 1].
    alpha : float or Schedule
        Step size in [0, 1] or a schedule (:mod:`rl101.schedules`); with ``per="visit"`` the
        count is :math:`n(s)`, the number of earlier updates of the state.
    rng : numpy.random.Generator
        The only source of randomness (actions, and the seed of the env's first reset).
    V0 : float or ndarray (S,), optional
        Initial values (default 0).
    max_steps : int, optional
        Cut episodes after this many steps (default: the env's time limit; safety net 100 000).
    callback : callable, optional
        ``callback(episode, V)`` after each episode with a copy of ``V`` (S,) (learning
        curves such as those of Sutton & Barto's example 6.2).

    Returns
    -------
    V : ndarray (S,)

    Raises
    ------
    TypeError
        ``env`` not an Env (or factory) with Discrete spaces, ``rng`` not a Generator,
        ``n_episodes`` not an integer, a number that is not a number.
    ValueError
        A policy of the wrong shape, gamma or alpha outside [0, 1], ``n_episodes < 1``.

    References
    ----------
    Sutton (1988); Sutton & Barto (2018), section 6.1 (tabular TD(0)); the Lecture 13 deck (TD
    learning: "update V(s) each time we experience (s, a, s', r)").
    """
    rng = ck.check_rng(rng, "td0")
    n_episodes = ck.check_positive_int(n_episodes, "n_episodes")
    gamma = ck.check_unit(gamma, "gamma")
    alpha_s = mf.alpha_schedule(alpha)
    cap = mf.check_max_steps(max_steps)
    ck.check_callable(callback, "callback")
    source = mf.EnvSource(env, "td0")
    S, A = source.n_states, source.n_actions
    V = mf.initial_v(V0, S).tolist()
    draw = mf.uniform_stream(rng).__next__
    act = mf.policy_sampler(policy, S, A, draw, rng, "td0")
    per = alpha_s.per
    n_s = [0] * S
    t = 0
    for ep in range(n_episodes):
        env_ep = source.env(ep)
        step = env_ep.step
        s = source.reset(env_ep, rng)
        alpha_v = alpha_s(ep) if per == "episode" else 0.0
        n = 0
        while n < cap:
            s2, r, terminated, truncated, _ = step(act(s))
            if per == "step":
                alpha_v = alpha_s(t)
            elif per == "visit":
                alpha_v = alpha_s(n_s[s])
                n_s[s] += 1
            target = r if terminated else r + gamma * V[s2]
            V[s] += alpha_v * (target - V[s])
            n += 1
            t += 1
            if terminated or truncated:
                break
            s = s2
        if callback is not None:
            callback(ep, np.array(V, dtype=float))
    return np.array(V, dtype=float)


# -------------------------------------------------------------------------------------------
# recording experience
# -------------------------------------------------------------------------------------------
def record_episodes(env, policy, *, n_episodes: int, rng: np.random.Generator,
                    max_steps: int | None = None) -> list[Episode]:
    """Run ``policy`` for ``n_episodes`` episodes and record each as an :class:`Episode`
    (``states`` (T + 1,), ``actions`` (T,), ``rewards`` (T,), ``terminated``).

    ``policy``: (S, A), (S,) or a callable ``policy(s, rng) -> a``. Episodes end in a terminal
    state, at the env's time limit, or after ``max_steps`` steps (``terminated=False``).
    The episodes feed :func:`model_based` and :func:`rl101.mc.first_visit_mc`.
    """
    rng = ck.check_rng(rng, "record_episodes")
    n_episodes = ck.check_positive_int(n_episodes, "n_episodes")
    cap = mf.check_max_steps(max_steps)
    source = mf.EnvSource(env, "record_episodes")
    draw = mf.uniform_stream(rng).__next__
    act = mf.policy_sampler(policy, source.n_states, source.n_actions, draw, rng,
                            "record_episodes")
    episodes = []
    for ep in range(n_episodes):
        env_ep = source.env(ep)
        s = source.reset(env_ep, rng)
        states, actions, rewards = [s], [], []
        terminated = False
        for _ in range(cap):
            a = act(s)
            s, r, terminated, truncated, _ = env_ep.step(a)
            s = int(s)
            states.append(s)
            actions.append(a)
            rewards.append(float(r))
            if terminated or truncated:
                break
        episodes.append(Episode(np.array(states, dtype=np.intp),
                                np.array(actions, dtype=np.intp),
                                np.array(rewards, dtype=float), bool(terminated)))
    return episodes


def collect_episodes(env, policy, *, n_episodes: int, rng: np.random.Generator,
                     max_steps: int | None = None) -> list[list[tuple]]:
    """Run ``policy`` and record each episode as a list of ``(s, a, r, s2, terminated)``.

    The transition-list form of :func:`record_episodes` (``ep.transitions()`` of each
    :class:`Episode`, same draws for the same ``rng``), kept because the chapter 4 exercise
    reads it. ``policy``: (S, A), (S,) or a callable ``policy(s, rng) -> a``. The tuples feed
    :func:`model_based` (which also takes 4-tuples ``(s, a, r, s2)``).
    """
    return [ep.transitions() for ep in record_episodes(env, policy, n_episodes=n_episodes,
                                                       rng=rng, max_steps=max_steps)]


# -------------------------------------------------------------------------------------------
# model-based learning
# -------------------------------------------------------------------------------------------
def _index(value, labels: Sequence[Any] | None, n: int | None, what: str, where: str) -> int:
    if labels is not None:
        try:
            return labels.index(value)
        except ValueError:
            if ck.is_int(value) and 0 <= value < len(labels):
                return int(value)
            raise ValueError(f"unknown {what} {value!r} in {where}; the {what}s are "
                             f"{list(labels)}") from None
    if not ck.is_int(value):
        raise TypeError(f"{what} {value!r} in {where} is not an integer; pass {what}s=[...] "
                         "labels to use names")
    if n is not None and not 0 <= value < n:
        raise ValueError(f"{what} {value} in {where} is outside 0..{n - 1}")
    return int(value)


def _transitions(episodes) -> Iterable[tuple[int, tuple]]:
    """``(episode index, (s, a, r, s2[, done]))`` for lists of tuples or Episode-like objects
    (``states`` (T + 1,), ``actions`` (T,), ``rewards`` (T,))."""
    if hasattr(episodes, "states") and hasattr(episodes, "actions"):
        episodes = [episodes]  # a single Episode
    for i, ep in enumerate(episodes):
        if hasattr(ep, "states") and hasattr(ep, "actions") and hasattr(ep, "rewards"):
            states, actions, rewards = list(ep.states), list(ep.actions), list(ep.rewards)
            if len(states) != len(actions) + 1 or len(rewards) != len(actions):
                raise ValueError(
                    f"episode {i}: states must have one more entry than actions and rewards "
                    f"(got {len(states)}, {len(actions)}, {len(rewards)})"
                )
            done = getattr(ep, "terminated", None) is True
            for t in range(len(actions)):
                if done and t == len(actions) - 1:
                    yield i, (states[t], actions[t], rewards[t], states[t + 1], True)
                else:
                    yield i, (states[t], actions[t], rewards[t], states[t + 1])
        else:
            for tr in ep:
                if len(tr) not in (4, 5):
                    raise ValueError(f"episode {i}: a transition is (s, a, r, s2) or "
                                     f"(s, a, r, s2, done); got {tr!r}")
                yield i, tuple(tr)


def model_based(
    episodes,
    n_states: int | None = None,
    n_actions: int | None = None,
    *,
    states: Sequence[Any] | None = None,
    actions: Sequence[Any] | None = None,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    r"""Empirical model learning: count the outcomes of each :math:`(s, a)` and normalise.

    .. math:: \hat T(s, a, s') = \frac{N(s, a, s')}{\sum_{s''} N(s, a, s'')}, \qquad
              \hat R(s, a, s') = \frac{1}{N(s, a, s')} \sum_{\text{visits}} r

    ("Count outcomes for each s, a; normalize to give an estimate of T(s, a, s'); discover
    R(s, a, s') when we experience (s, a, s')", the Lecture 13 deck).

    Parameters
    ----------
    episodes : iterable
        Each episode a list of transitions ``(s, a, r, s2)`` (or ``(s, a, r, s2, done)``, as
        :func:`collect_episodes` records them), or an Episode-like object with ``states``
        (T + 1,), ``actions`` (T,) and ``rewards`` (T,) (:class:`rl101.mc.Episode`).
    n_states, n_actions : int, optional
        ``S`` and ``A``; default: ``len(states)`` / ``len(actions)``, or one more than the
        largest index seen.
    states, actions : sequences, optional
        Labels: transitions may then name states and actions, e.g.
        ``("B", "east", -1, "C")``; indices follow the order of the labels.

    Returns
    -------
    T_hat : ndarray (S, A, S)
        Rows of unvisited pairs are all zero (no data; :func:`model_based_mdp` makes them
        self-loops).
    R_hat : ndarray (S, A, S)
        The mean observed reward of each observed transition, 0 elsewhere.
    counts : ndarray of int (S, A, S)
        :math:`N(s, a, s')`.

    Example (the Lecture 13 deck: four episodes, :math:`\hat T(C, east, D) = 3/4`)::

        T, R, N = model_based(episodes, states=list("ABCDEx"),
                              actions=["north", "east", "exit"])

    References: Sutton & Barto (2018), section 8.1; the Lecture 13 deck ("Model-based learning").
    """
    states = list(states) if states is not None else None
    actions = list(actions) if actions is not None else None
    if states is not None and n_states is not None and len(states) != n_states:
        raise ValueError(f"{len(states)} state labels for n_states = {n_states}")
    if actions is not None and n_actions is not None and len(actions) != n_actions:
        raise ValueError(f"{len(actions)} action labels for n_actions = {n_actions}")
    S = n_states if n_states is not None else (len(states) if states is not None else None)
    A = n_actions if n_actions is not None else (len(actions) if actions is not None else None)
    for name, value in (("n_states", S), ("n_actions", A)):
        if value is not None:
            ck.check_positive_int(value, name)

    rows = []
    for i, tr in _transitions(episodes):
        where = f"episode {i}"
        s = _index(tr[0], states, S, "state", where)
        a = _index(tr[1], actions, A, "action", where)
        s2 = _index(tr[3], states, S, "state", where)
        try:
            r = float(tr[2])
        except (TypeError, ValueError):
            raise TypeError(f"{where}: the reward {tr[2]!r} is not a number (transitions "
                             "are (s, a, r, s2))") from None
        if not np.isfinite(r):
            raise ValueError(f"{where}: the reward {r} is not finite")
        rows.append((s, a, s2, r))
    if S is None:
        S = 1 + max([max(s, s2) for s, _, s2, _ in rows], default=-1)
    if A is None:
        A = 1 + max([a for _, a, _, _ in rows], default=-1)
    if S < 1 or A < 1:
        raise ValueError("no transitions: give n_states and n_actions, or some episodes")
    counts = np.zeros((S, A, S), dtype=np.int64)
    reward_sum = np.zeros((S, A, S))
    if rows:
        s, a, s2, r = (np.array(col) for col in zip(*rows, strict=True))
        np.add.at(counts, (s, a, s2), 1)
        np.add.at(reward_sum, (s, a, s2), r)
    n_sa = counts.sum(axis=2, keepdims=True)
    with np.errstate(invalid="ignore", divide="ignore"):
        T_hat = np.where(n_sa > 0, counts / np.maximum(n_sa, 1), 0.0)
        R_hat = np.where(counts > 0, reward_sum / np.maximum(counts, 1), 0.0)
    return T_hat, R_hat, counts


def model_based_mdp(
    episodes,
    n_states: int | None = None,
    n_actions: int | None = None,
    *,
    gamma: float,
    states: Sequence[Any] | None = None,
    actions: Sequence[Any] | None = None,
    terminal=None,
) -> MDP:
    r"""The MDP learned from observed episodes (:func:`model_based`), ready for
    :mod:`rl101.dp`: "solve for values as if the learned model were correct".

    ``P`` is :math:`\hat T` and ``R`` is :math:`\hat R`, except that a pair :math:`(s, a)`
    never tried is a **self-loop with reward 0** (``P[s, a, s] = 1``): the model knows
    nothing about it, and this choice neither invents rewards nor creates new paths.

    **Terminal states**: those in ``terminal`` (indices, labels or a bool mask), plus every
    state reached by a transition flagged ``done`` and every state that appears in the data
    but was never left (the deck's exit state ``x``); with the self-loop rule these are
    absorbing with reward 0 already, so flagging them lets ``gamma = 1`` be solved.

    Returns
    -------
    MDP
        ``P``, ``R`` of shape (S, A, S), with the given labels.

    References: Sutton & Barto (2018), section 8.1; the Lecture 13 deck ("Model-based learning":
    "learn the model empirically through experience; solve for values as if the learned
    model were correct").
    """
    T_hat, R_hat, counts = model_based(episodes, n_states, n_actions, states=states,
                                       actions=actions)
    S = T_hat.shape[0]
    states_l = list(states) if states is not None else None
    unvisited = counts.sum(axis=2) == 0  # (S, A)
    P = T_hat.copy()
    R = R_hat.copy()
    idx_s, idx_a = np.nonzero(unvisited)
    P[idx_s, idx_a, idx_s] = 1.0
    R[idx_s, idx_a, :] = 0.0

    term = np.zeros(S, dtype=bool)
    seen_as_next = counts.sum(axis=(0, 1)) > 0
    never_left = unvisited.all(axis=1)
    term |= seen_as_next & never_left
    for i, tr in _transitions(episodes):
        if len(tr) == 5 and tr[4]:
            term[_index(tr[3], states_l, S, "state", f"episode {i}")] = True
    if terminal is not None:
        mask = np.asarray(terminal)
        if mask.dtype == bool and mask.shape == (S,):
            term |= mask
        else:
            for x in np.atleast_1d(np.asarray(terminal, dtype=object)):
                term[_index(x, states_l, S, "state", "terminal")] = True
    for s in np.flatnonzero(term):
        if not unvisited[s].all():
            label = states_l[s] if states_l else s
            raise ValueError(
                f"state {label!r} is marked terminal but the episodes leave it; a terminal "
                "state is absorbing"
            )
    return MDP(P, R, gamma, terminal=term, states=states_l,
               actions=list(actions) if actions is not None else None)


# -------------------------------------------------------------------------------------------
# sample-based policy evaluation
# -------------------------------------------------------------------------------------------
def sample_based_evaluation(
    mdp: MDP,
    policy,
    *,
    n_samples: int,
    n_sweeps: int,
    rng: np.random.Generator,
    V0=None,
    return_history: bool = False,
):
    r"""Iterative policy evaluation with sampled outcomes instead of the model's expectation.

    The Lecture 13 deck's "sample-based policy evaluation": for every state, take ``n_samples``
    outcomes :math:`s'_1, \dots, s'_n` of :math:`(s, \pi(s))` and average

    .. math:: sample_i = R(s, \pi(s), s'_i) + \gamma V_k^\pi(s'_i), \qquad
              V_{k+1}^\pi(s) \leftarrow \frac{1}{n} \sum_{i=1}^{n} sample_i

    The MDP serves only as a simulator (a generative model that can be put in any state);
    the estimate is unbiased for one sweep but keeps a sampling noise of order
    :math:`1/\sqrt{n}` however many sweeps are run. The deck's point: a real agent cannot
    "rewind time" to resample from :math:`s`, hence TD learning, which uses the one
    outcome it gets (:func:`td0`).

    Parameters
    ----------
    mdp : MDP
        The simulator (dense or sparse).
    policy : ndarray (S, A) or (S,)
        A stochastic policy samples :math:`a \sim \pi(s)` for each outcome.
    n_samples : int
        Outcomes per state and sweep.
    n_sweeps : int
        Number of synchronous sweeps :math:`k = 0, \dots, K-1`.
    rng : numpy.random.Generator
    V0 : ndarray (S,), optional
        Initial values (default 0); terminal states are held at 0.
    return_history : bool
        Also return the list of iterates :math:`V_1, \dots, V_K`: ``(V, history)``. (A flag
        that changes the return type: kept because chapter 4 uses it; new functions return a
        NamedTuple instead.)

    Returns
    -------
    V : ndarray (S,)  (and the history if asked)

    References: the Lecture 13 deck ("Sample-based policy evaluation?"); Sutton & Barto (2018),
    section 4.1 (the expected update it samples).
    """
    ck.check_mdp(mdp, "sample_based_evaluation")
    rng = ck.check_rng(rng, "sample_based_evaluation")
    n = ck.check_positive_int(n_samples, "n_samples")
    K = ck.check_positive_int(n_sweeps, "n_sweeps")
    S, A = mdp.shape
    pol = as_policy_matrix(policy, S, A)
    V = mf.initial_v(V0, S)
    V[mdp.terminal] = 0.0
    out = mdp.outcomes  # the MDP's cached outcome table
    indptr, nxt, rew, cum_local = out.indptr, out.next_state, out.reward, out.cum
    live = np.flatnonzero(~mdp.terminal)
    pol_cum = np.cumsum(pol, axis=1)
    history = []
    for _ in range(K):
        # one action and one outcome per (state, sample), all states at once
        s_rep = np.repeat(live, n)
        u = rng.random(s_rep.size)
        a = np.minimum((pol_cum[s_rep] <= u[:, None] * pol_cum[s_rep, -1:]).sum(axis=1), A - 1)
        row = s_rep * A + a
        lo, hi = indptr[row], indptr[row + 1]
        u2 = rng.random(s_rep.size)
        # inverse-CDF draw inside each row's slice of the outcomes
        k = lo.copy()
        width = hi - lo
        for j in range(int(width.max()) if width.size else 0):
            step = (j < width - 1) & (cum_local[np.minimum(lo + j, len(cum_local) - 1)] <= u2)
            k += step
        samples = rew[k] + mdp.gamma * V[nxt[k]]
        V_new = np.zeros(S)
        V_new[live] = samples.reshape(len(live), n).mean(axis=1)
        V = V_new
        if return_history:
            history.append(V.copy())
    return (V, history) if return_history else V
