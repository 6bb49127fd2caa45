r"""Value-function approximation: features, semi-gradient TD and SARSA, LSTD, approximate and
fitted Q-iteration, and the deadly triad.

When the state space is too large for a table (the RL 101 deck's 7-DoF arm, Go, chess) the
value is a function with parameters, :math:`\hat v(x, \mathbf{w}) = \mathbf{w}^\top
\boldsymbol\phi(x)` for *linear* features :math:`\boldsymbol\phi(x) \in \mathbb{R}^d` of a state
:math:`x` (the book's notation: Sutton & Barto write :math:`\mathbf{x}(s)`).

* **Feature maps** (callables ``phi(states) -> (..., d)``): :class:`OneHot` (a table is the
  special case), :class:`StateAggregation`, :class:`RBF`, and :class:`TileCoder` (vectorised,
  exactly one active tile per tiling, asymmetric offsets, optional hashing).
* **Prediction** from recorded :class:`Transitions`: :func:`gradient_mc`,
  :func:`semi_gradient_td0` (and its single update :func:`semi_gradient_td0_update`),
  :func:`n_step_semi_gradient_td` (and :func:`n_step_semi_gradient_td_runs`, many runs and
  step sizes at once), :func:`lstd`; their common limit, the projected Bellman fixed point,
  in expectation: :func:`td_fixed_point`, :func:`expected_td_iterates`, :func:`project`,
  :func:`on_policy_distribution`.
* **Control**: :func:`semi_gradient_sarsa` (any Gymnasium env, tile-coded),
  :func:`mountain_car_sarsa` (Sutton & Barto's figures 10.1-10.2, many runs at once).
* **Batch (offline) control**: :func:`approximate_q_iteration` (the RL 101 deck's approximate
  Q-iteration with its projection step; ``alpha = 1`` is least-squares Q-iteration,
  :func:`least_squares_q_iteration`), :func:`fitted_q_iteration` (extra-trees, Ernst et al.
  2005); :func:`mdp_transitions` turns a known MDP into a weighted batch.
* **Off-policy divergence**: :func:`off_policy_td` (semi-gradient, diverges on Baird's
  counterexample, :func:`rl101.envs.approx.baird`) and :func:`tdc` (gradient-TD, does not).

Randomness only through ``rng`` (a ``numpy.random.Generator``).

References: Sutton & Barto (2018), chapters 9-11; Bradtke & Barto (1996) (LSTD); Tsitsiklis &
Van Roy (1997) (the TD fixed point); Ernst, Geurts & Wehenkel (2005) (fitted Q-iteration);
Riedmiller (2005) (NFQ); Busoniu et al. (2010) (least-squares approximate Q-iteration, the
the RL 101 deck); Baird (1995); Sutton et al. (2009) (TDC).
"""

from __future__ import annotations

# Layout: a package of three files (the flat module had grown past 1,300 lines): features.py
# (feature maps), prediction.py (TD, MC, LSTD, the TD fixed point, off-policy TD),
# control.py (semi-gradient SARSA, Q-iteration, fitted Q-iteration). Every public name is
# re-exported here: ``from rl101 import fa; fa.lstd(...)`` as before.
from rl101._units import OneHot  # noqa: F401 (the one-hot table, shared with rl101.dqn)
from rl101.fa.control import (  # noqa: F401
    FittedQ,
    LinearControl,
    MountainCarRuns,
    QIteration,
    approximate_q_iteration,
    fitted_q_iteration,
    least_squares_q_iteration,
    mountain_car_sarsa,
    mountain_car_tiles,
    semi_gradient_sarsa,
)
from rl101.fa.features import (  # noqa: F401
    RBF,
    StateAggregation,
    TileCoder,
)
from rl101.fa.prediction import (  # noqa: F401
    Transitions,
    expected_td_iterates,
    from_episodes,
    gradient_mc,
    lstd,
    mdp_transitions,
    n_step_semi_gradient_td,
    n_step_semi_gradient_td_runs,
    off_policy_td,
    on_policy_distribution,
    project,
    semi_gradient_td0,
    semi_gradient_td0_update,
    td_fixed_point,
    tdc,
)

__all__ = [
    "RBF",
    "FittedQ",
    "MountainCarRuns",
    "OneHot",
    "QIteration",
    "StateAggregation",
    "TileCoder",
    "Transitions",
    "approximate_q_iteration",
    "expected_td_iterates",
    "fitted_q_iteration",
    "from_episodes",
    "gradient_mc",
    "least_squares_q_iteration",
    "lstd",
    "mdp_transitions",
    "mountain_car_sarsa",
    "n_step_semi_gradient_td",
    "n_step_semi_gradient_td_runs",
    "off_policy_td",
    "on_policy_distribution",
    "project",
    "semi_gradient_sarsa",
    "semi_gradient_td0",
    "semi_gradient_td0_update",
    "td_fixed_point",
    "tdc",
]
