r"""Linear control and batch methods: semi-gradient SARSA (Mountain Car with tile coding),
approximate / least-squares Q-iteration, fitted Q-iteration with tree regressors; part of
:mod:`rl101.fa`.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from rl101 import _checks
from rl101 import _modelfree as mf
from rl101.fa.features import TileCoder, _check_step, _feature_matrix
from rl101.fa.prediction import _check_transitions, _size


# -------------------------------------------------------------------------------------------
# control: semi-gradient SARSA with tile coding
# -------------------------------------------------------------------------------------------
class LinearControl(NamedTuple):
    """The result of :func:`semi_gradient_sarsa`."""

    w: np.ndarray        #: (A, n_features): q(x, a) = sum of w[a, active tiles of x]
    history: np.ndarray  #: one row per episode: return, length, terminated


def _greedy(q: np.ndarray, u: np.ndarray) -> np.ndarray:
    """Greedy actions of rows ``q`` (n, A), ties broken by the uniform draws ``u`` (n,)."""
    best = q == q.max(axis=-1, keepdims=True)
    k = best.sum(axis=-1)
    pick = np.minimum((u * k).astype(np.int64), k - 1)  # the pick-th tied action
    return np.argmax(np.cumsum(best, axis=-1) > pick[..., None], axis=-1)


def semi_gradient_sarsa(env, tiles: TileCoder, *, n_episodes: int, alpha: float,
                        rng: np.random.Generator, gamma: float = 1.0, epsilon: float = 0.0,
                        max_steps: int | None = None, w0=None) -> LinearControl:
    r"""Episodic semi-gradient SARSA with tile-coded action values, in a Gymnasium env.

    .. math:: \mathbf{w}_a \leftarrow \mathbf{w}_a + \alpha \left[r + \gamma\,
              \hat q(x', a', \mathbf{w}) - \hat q(x, a, \mathbf{w})\right]
              \boldsymbol\phi(x), \qquad \hat q(x, a) = \sum_{i \in \text{tiles}(x)} w_{a,i}

    with :math:`a'` :math:`\varepsilon`-greedy in :math:`x'` (ties broken at random) and no
    bootstrapping when :math:`x'` is terminal; a truncated episode (``truncated``) is cut
    without that terminal update. ``alpha`` is per update: Sutton & Barto's
    :math:`\alpha = 0.5/8` with 8 tilings is ``alpha=0.5 / 8``.

    Gymnasium's ``MountainCar-v0`` stops episodes at 200 steps; the book's episodes are not cut:
    pass ``gymnasium.make("MountainCar-v0", max_episode_steps=10_000)`` (or the unwrapped
    env with ``max_steps``). :func:`mountain_car_sarsa` runs many cars at once.

    Returns :class:`LinearControl` ``(w (A, n_features), history)``.

    Sutton & Barto (2018), section 10.1 (episodic semi-gradient SARSA box), example 10.1.
    """
    rng = _checks.check_rng(rng, "semi_gradient_sarsa")
    n_episodes = _checks.check_positive_int(n_episodes, "n_episodes")
    gamma = _checks.check_unit(gamma, "gamma")
    alpha = _check_step(alpha)
    epsilon = _checks.check_unit(epsilon, "epsilon")
    cap = mf.check_max_steps(max_steps)
    A = int(env.action_space.n)
    w = np.zeros((A, tiles.n_features)) if w0 is None else np.array(w0, dtype=float)
    if w.shape != (A, tiles.n_features):
        raise ValueError(f"w0 must have shape ({A}, {tiles.n_features}); got {w.shape}")
    history = mf.new_history(n_episodes)
    draw = mf.uniform_stream(rng).__next__

    def choose(idx) -> int:
        if epsilon > 0 and draw() < epsilon:
            return int(draw() * A)
        return int(_greedy(w[:, idx].sum(axis=1), np.array(draw())))

    for ep in range(n_episodes):
        obs, _ = env.reset(seed=int(rng.integers(2**31))) if ep == 0 else env.reset()
        idx = tiles.active(obs)
        a = choose(idx)
        ret, n, terminated = 0.0, 0, False
        while n < cap:
            obs2, r, terminated, truncated, _ = env.step(a)
            ret += float(r)
            n += 1
            q = w[a, idx].sum()
            # the semi-gradient of q = sum_i w[a, idx_i] is phi(x): a tile index repeated by a
            # hash collision counts twice, hence np.add.at (w[a, idx] += ... adds it once)
            if terminated:
                np.add.at(w[a], idx, alpha * (r - q))
                break
            idx2 = tiles.active(obs2)
            a2 = choose(idx2)
            np.add.at(w[a], idx, alpha * (r + gamma * w[a2, idx2].sum() - q))
            if truncated:
                break
            idx, a = idx2, a2
        history[ep] = (ret, n, terminated)
    return LinearControl(w, history)


class MountainCarRuns(NamedTuple):
    """The result of :func:`mountain_car_sarsa`."""

    steps: np.ndarray       #: (n_runs, n_episodes) steps of each episode
    w: np.ndarray           #: (n_runs, 3, n_features) final weights
    snapshots: dict         #: episode -> (3, n_features) weights of run 0 after it
    tiles: TileCoder        #: the tile coder used


def mountain_car_tiles(n_tilings: int = 8, n_tiles: int = 8) -> TileCoder:
    """Sutton & Barto's tile coder for Mountain Car: ``n_tilings`` tilings of
    ``n_tiles x n_tiles`` over position x velocity (8 x 81 = 648 features)."""
    from rl101.envs.approx import MountainCarVec

    return TileCoder(MountainCarVec.low, MountainCarVec.high, n_tiles, n_tilings)


def mountain_car_sarsa(*, n_runs: int, n_episodes: int, alpha,
                       rng: np.random.Generator, n_tilings: int = 8, n_tiles: int = 8,
                       epsilon: float = 0.0, gamma: float = 1.0, max_steps: int = 100_000,
                       snapshot_episodes=()) -> MountainCarRuns:
    r"""Semi-gradient SARSA on Mountain Car, ``n_runs`` independent runs at once.

    The algorithm of :func:`semi_gradient_sarsa` (tile coding, :math:`\varepsilon`-greedy with
    random tie-breaking, :math:`\hat q` initialised to 0, which is optimistic since every
    reward is -1) for a batch of cars (:class:`rl101.envs.approx.MountainCarVec`: Gymnasium's
    dynamics, no 200-step limit). Each run proceeds through its own episodes; the batch steps
    until every run has finished ``n_episodes``. ``alpha`` is per update (``0.5 / 8``), a
    float or one per run, shape ``(n_runs,)`` (several step sizes in one batch: the
    figure's three curves cost one pass). ``max_steps`` caps one episode (a safety net, never
    reached at the book's settings; a capped episode ends without bootstrapping).

    Returns :class:`MountainCarRuns`: ``steps`` (n_runs, n_episodes) for figure 10.2, the final
    weights, and the weights of run 0 after each episode of ``snapshot_episodes`` (figure
    10.1: :math:`-\max_a \hat q` is the cost-to-go).

    Sutton & Barto (2018), example 10.1, figures 10.1 and 10.2.
    """
    from rl101.envs.approx import MountainCarVec

    rng = _checks.check_rng(rng, "mountain_car_sarsa")
    n_runs = _checks.check_positive_int(n_runs, "n_runs")
    n_episodes = _checks.check_positive_int(n_episodes, "n_episodes")
    alphas = np.broadcast_to(np.asarray(alpha, dtype=float), (n_runs,)).copy() \
        if np.ndim(alpha) <= 1 and np.size(alpha) in (1, n_runs) else None
    if alphas is None or not np.all(np.isfinite(alphas) & (alphas >= 0)):
        raise ValueError(f"alpha must be a number >= 0 or one per run ({n_runs},); got "
                         f"{alpha!r}")
    epsilon = _checks.check_unit(epsilon, "epsilon")
    gamma = _checks.check_unit(gamma, "gamma")
    max_steps = _checks.check_positive_int(max_steps, "max_steps")
    tiles = mountain_car_tiles(n_tilings, n_tiles)
    A, F = MountainCarVec.n_actions, tiles.n_features
    wanted = {int(e) for e in snapshot_episodes}
    w = np.zeros(n_runs * A * F)                  # flat: w[(run * A + a) * F + tile]
    run_base = (np.arange(n_runs) * A * F)[:, None]  # (n, 1)
    act_base = (np.arange(A) * F)[None, :, None]     # (1, A, 1)

    def choose(flat_idx):
        """flat_idx (n, A, n_tilings) -> q (n, A) and the epsilon-greedy actions (n,)."""
        q = w[flat_idx].sum(axis=2)
        best = q == q.max(axis=1, keepdims=True)
        a = np.argmax(best * (1.0 + rng.random((n_runs, A))), axis=1)  # uniform among ties
        if epsilon > 0:
            explore = rng.random(n_runs) < epsilon
            a = np.where(explore, rng.integers(0, A, n_runs), a)
        return q, a

    # tiles.active without its argument checks (the cars never leave the box): the tile of
    # each tiling, offset by its run's and each action's block of w
    scale = 1.0 / tiles.width
    offsets = tiles.offsets[None]                                    # (1, n_tilings, 2)
    block = (run_base[:, :, None] + act_base + tiles._base[None, None, :]).astype(float)
    stride = float(tiles.n_tiles[0] + 1)

    def flat(obs):
        c = np.floor(((obs - tiles.low) * scale)[:, None, :] + offsets)  # (n, n_tilings, 2)
        return (block + (c[..., 0] + stride * c[..., 1])[:, None, :]).astype(np.int64)

    rows = np.arange(n_runs)
    cars = MountainCarVec(n_runs)
    fidx = flat(cars.reset(rng))
    _, a = choose(fidx)
    episode = np.zeros(n_runs, dtype=np.int64)
    length = np.zeros(n_runs, dtype=np.int64)
    steps = np.zeros((n_runs, n_episodes), dtype=np.int64)
    snapshots = {}
    learning = np.ones(n_runs, dtype=bool)
    step_size = alphas.copy()
    while learning.any():
        obs2, r, done = cars.step(a)
        length += 1
        done |= length >= max_steps
        if done.any():  # restart the finished cars now; their update does not bootstrap
            finished = np.flatnonzero(done & learning)
            steps[finished, episode[finished]] = length[finished]
            episode[finished] += 1
            length[done] = 0
            obs2 = cars.reset(rng, done)
        fidx2 = flat(obs2)
        q2, a2 = choose(fidx2)
        taken = fidx[rows, a]                                        # (n, n_tilings)
        target = r + np.where(done, 0.0, gamma * q2[rows, a2])
        # one tile per tiling, tilings in disjoint blocks: no index repeats within a row
        w[taken] += (step_size * (target - w[taken].sum(axis=1)))[:, None]
        if done[0] and int(episode[0]) in wanted and learning[0]:
            snapshots[int(episode[0])] = w[: A * F].reshape(A, F).copy()
        learning &= episode < n_episodes
        step_size = np.where(learning, alphas, 0.0)
        fidx, a = fidx2, a2
    return MountainCarRuns(steps, w.reshape(n_runs, A, F), snapshots, tiles)


# -------------------------------------------------------------------------------------------
# batch control: approximate / least-squares Q-iteration, fitted Q-iteration
# -------------------------------------------------------------------------------------------
class QIteration(NamedTuple):
    """The result of :func:`approximate_q_iteration`."""

    theta: np.ndarray  #: (A, d): Q(x, a) = theta[a] . phi(x)
    info: dict         #: n_iter, deltas (||theta_{n+1} - theta_n||_inf), history (optional)


def _fit_per_action(X, a, y, rho, A):
    """argmin_theta sum_i rho_i (y_i - theta[a_i] . x_i)^2: one weighted least squares per
    action (the features of (x, a) are phi(x) in block a); minimum-norm where singular."""
    theta = np.zeros((A, X.shape[1]))
    sq = np.sqrt(rho)
    for b in range(A):
        m = a == b
        if m.any():
            theta[b] = np.linalg.lstsq(X[m] * sq[m, None], y[m] * sq[m], rcond=None)[0]
    return theta


def approximate_q_iteration(transitions, features, *, n_actions: int, gamma: float,
                            n_iter: int, alpha: float = 1.0, weights=None, theta0=None,
                            tol: float | None = None, keep_history: bool = False
                            ) -> QIteration:
    r"""Approximate Q-iteration with linear features on a batch of transitions.

    The RL 101 deck's three steps (after Busoniu et al. 2010), for :math:`n = 0, 1, \dots`:

    1. *update* on every sample :math:`l`:
       :math:`q_l = (1 - \alpha)\, \hat Q_n(x_l, a_l) + \alpha \bigl(r_l + \gamma
       \max_{a'} \hat Q_n(x'_l, a')\bigr)` (no max term when :math:`x'_l` is terminal);
    2. *projection* back onto the representable functions, by least squares:

       .. math:: \theta_{n+1} = \operatorname*{arg\,min}_{\theta} \sum_l \rho_l
                 \left(q_l - \theta^\top F(x_l, a_l)\right)^2

       (an **arg min**: the deck's "offline least squares" slide writes argmax, which would
       have no solution);
    3. stop after ``n_iter`` iterations or when :math:`\|\theta_{n+1} - \theta_n\|_\infty <`
       ``tol``.

    With ``alpha = 1`` it is offline least-squares Q-iteration
    (:func:`least_squares_q_iteration`). Features: :math:`F(x, a) = \mathbf{e}_a \otimes
    \boldsymbol\phi(x)`, one weight vector per action, ``theta`` (A, d), so the fit splits into one
    least-squares problem per action. With one-hot ``x`` and the weighted batch of
    :func:`mdp_transitions` each iteration is exactly one sweep of value iteration. Not a
    contraction in general: convergence depends "case to case on dynamics, feature vectors and
    projections" (the deck).

    Parameters
    ----------
    transitions : Transitions
    features : feature map or ndarray (S, d)
    n_actions : int
    gamma : float
    n_iter : int
        Maximum number of iterations.
    alpha : float in (0, 1]
    weights : ndarray (N,), optional
        :math:`\rho_l` (default 1).
    theta0 : ndarray (A, d), optional
        Default 0.
    tol : float, optional
    keep_history : bool
        Keep every ``theta_n`` in ``info["history"]``.

    Returns :class:`QIteration` ``(theta (A, d), info)``.
    """
    batch = _check_transitions(transitions, "approximate_q_iteration")
    A = _checks.check_positive_int(n_actions, "n_actions")
    gamma = _checks.check_unit(gamma, "gamma")
    n_iter = _checks.check_positive_int(n_iter, "n_iter")
    alpha = _checks.check_unit(alpha, "alpha")
    if alpha == 0:
        raise ValueError("alpha must lie in (0, 1]: alpha = 0 never moves")
    X = _feature_matrix(features, batch.s)
    X2 = _feature_matrix(features, batch.s2)
    a = np.asarray(batch.a, dtype=np.int64)
    if a.size and (a.min() < 0 or a.max() >= A):
        raise ValueError(f"actions must lie in 0..{A - 1}")
    rho = np.ones(_size(batch)) if weights is None else np.asarray(weights, dtype=float)
    if rho.shape != (_size(batch),) or np.any(rho < 0):
        raise ValueError(f"weights must be >= 0 with shape ({_size(batch)},)")
    d = X.shape[1]
    theta = np.zeros((A, d)) if theta0 is None else np.array(theta0, dtype=float)
    if theta.shape != (A, d):
        raise ValueError(f"theta0 must have shape ({A}, {d}); got {theta.shape}")
    cont = ~batch.terminated
    deltas, history = [], []
    for _ in range(n_iter):
        q_next = (X2 @ theta.T).max(axis=1)                  # max_a' Q_n(s', a')
        sample = batch.r + gamma * np.where(cont, q_next, 0.0)
        q_now = np.einsum("nd,nd->n", X, theta[a])
        target = (1 - alpha) * q_now + alpha * sample        # 1. update
        new = _fit_per_action(X, a, target, rho, A)          # 2. projection (arg min)
        deltas.append(float(np.abs(new - theta).max()))
        theta = new
        if keep_history:
            history.append(theta.copy())
        if tol is not None and deltas[-1] < tol:             # 3. stopping rule
            break
    info = {"n_iter": len(deltas), "deltas": deltas}
    if keep_history:
        info["history"] = history
    return QIteration(theta, info)


def least_squares_q_iteration(transitions, features, *, n_actions: int, gamma: float,
                              n_iter: int, **kwargs) -> QIteration:
    r"""Offline least-squares Q-iteration: :func:`approximate_q_iteration` with
    ``alpha = 1``,

    .. math:: \theta_{n+1} = \operatorname*{arg\,min}_\theta \sum_l
              \Bigl(r_l + \gamma \max_{a'} \theta_n^\top F(x'_l, a')
              - \theta^\top F(x_l, a_l)\Bigr)^2 .
    """
    return approximate_q_iteration(transitions, features, n_actions=n_actions, gamma=gamma,
                                   n_iter=n_iter, alpha=1.0, **kwargs)


class FittedQ:
    """The action-value function learned by :func:`fitted_q_iteration`.

    ``predict(states) -> (N, A)``; ``act(state) -> int`` (greedy); ``info`` holds
    ``n_iter`` and ``deltas`` (the largest change of Q on the batch per iteration).
    """

    def __init__(self, regressor, n_actions: int, info: dict) -> None:
        self.regressor = regressor
        self.n_actions = n_actions
        self.info = info

    def predict(self, states) -> np.ndarray:
        s = np.asarray(states, dtype=float)
        s = s[:, None] if s.ndim == 1 else s
        if self.regressor is None:
            return np.zeros((s.shape[0], self.n_actions))
        return _predict_all(self.regressor, s, self.n_actions)

    def act(self, state) -> int:
        return int(np.argmax(self.predict(np.atleast_2d(np.asarray(state, dtype=float)))[0]))


def _predict_all(reg, s: np.ndarray, A: int) -> np.ndarray:
    N = s.shape[0]
    inputs = np.concatenate([np.repeat(s, A, axis=0),
                             np.tile(np.arange(A), N)[:, None].astype(float)], axis=1)
    return reg.predict(inputs).reshape(N, A)


def fitted_q_iteration(transitions, *, n_actions: int, gamma: float, n_iter: int,
                       rng: np.random.Generator, n_estimators: int = 50,
                       min_samples_split: int = 2, regressor=None) -> FittedQ:
    r"""Fitted Q-iteration (Ernst, Geurts & Wehenkel 2005) with extra-trees.

    The RL 101 deck's "offline non-parametric approximate Q-iteration": for
    :math:`n = 0, 1, \dots`, build the regression set
    :math:`\{((x_l, a_l),\, r_l + \gamma \max_{a'} \hat Q_n(x'_l, a'))\}` (no max term when
    :math:`x'_l` is terminal) and fit :math:`\hat Q_{n+1}` by supervised learning, here an
    ensemble of extremely randomised trees (Geurts et al. 2006) on the inputs
    ``(state..., action)``. Riedmiller's NFQ (2005) is the same loop with a neural network
    (chapter 8). Trees average targets: the iteration cannot blow up, unlike linear
    extrapolation.

    Parameters
    ----------
    transitions : Transitions
        Observations ``s`` (N, k) or (N,).
    n_actions, gamma, n_iter : as in :func:`approximate_q_iteration`
    rng : numpy.random.Generator
        Seeds the trees (``random_state`` drawn from it at every iteration).
    n_estimators, min_samples_split : int
        Ernst et al.'s M = 50 trees, :math:`n_{min} = 2`.
    regressor : callable, optional
        ``regressor(random_state) -> an unfitted scikit-learn regressor`` (default
        ``ExtraTreesRegressor``).

    Returns :class:`FittedQ`.
    """
    batch = _check_transitions(transitions, "fitted_q_iteration")
    rng = _checks.check_rng(rng, "fitted_q_iteration")
    A = _checks.check_positive_int(n_actions, "n_actions")
    gamma = _checks.check_unit(gamma, "gamma")
    n_iter = _checks.check_positive_int(n_iter, "n_iter")
    if regressor is None:
        from sklearn.ensemble import ExtraTreesRegressor  # lazy: scikit-learn is heavy

        n_est = _checks.check_positive_int(n_estimators, "n_estimators")
        n_min = _checks.check_positive_int(min_samples_split, "min_samples_split")

        def regressor(seed):
            return ExtraTreesRegressor(n_estimators=n_est, min_samples_split=max(n_min, 2),
                                       max_features=None, random_state=seed, n_jobs=1)

    s = np.asarray(batch.s, dtype=float)
    s = s[:, None] if s.ndim == 1 else s
    s2 = np.asarray(batch.s2, dtype=float)
    s2 = s2[:, None] if s2.ndim == 1 else s2
    inputs = np.concatenate([s, np.asarray(batch.a, dtype=float)[:, None]], axis=1)
    cont = ~batch.terminated
    reg, deltas, prev = None, [], np.zeros(_size(batch))
    for _ in range(n_iter):
        q_next = np.zeros(_size(batch)) if reg is None else _predict_all(reg, s2, A).max(axis=1)
        y = batch.r + gamma * np.where(cont, q_next, 0.0)
        reg = regressor(int(rng.integers(2**31)))
        reg.fit(inputs, y)
        fitted = reg.predict(inputs)
        deltas.append(float(np.abs(fitted - prev).max()))
        prev = fitted
    return FittedQ(reg, A, {"n_iter": n_iter, "deltas": deltas})
