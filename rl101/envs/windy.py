r"""Two small examples of Sutton & Barto's chapter 6: the windy gridworld and the
maximization-bias MDP.

**Windy gridworld** (example 6.5). A 7 x 10 grid; the agent starts at row 3, column 0 and must
reach the goal at row 3, column 7. An upward wind blows through the middle columns with the
strengths ``(0, 0, 0, 1, 1, 1, 2, 2, 1, 0)``: after each move the agent is pushed that many
cells North, by the wind of the column it moved *from* (Sutton & Barto: "the resultant next
states are shifted upward by a 'wind,' the strength of which varies from column to column"),
and never beyond the grid's edges. Every step pays -1 until the goal is reached, undiscounted
(``gamma = 1``). Actions are the library's one order ``N, E, S, W``
(:data:`rl101.envs.ACTIONS`). The shortest path takes 15 steps. A deterministic policy can fail
to terminate (push against an edge for ever): the "greedy agent bumps into the border" effect
that stalls Monte Carlo control and not TD control.

**Maximization bias** (example 6.7, figure 6.5). From state A, *left* leads to state B with
reward 0 and *right* ends the episode with reward 0; from B, each of ``n_b`` actions ends the
episode with a reward of mean -0.1 and standard deviation 1. Going left is worse (expected
return -0.1), yet Q-learning, whose target takes a maximum over noisy estimates, goes left
far more often than an epsilon-greedy optimum at first. Two deviations keep the MDP tabular,
both with the same expectations as the book's version:

* the reward of B's actions is -0.1 + 1 or -0.1 - 1 with probability 1/2 each (Sutton & Barto
  draw it from a normal distribution N(-0.1, 1): the same mean and variance), recorded as two
  terminal states "end (+)" and "end (-)" so that the reward is a function of the transition;
* an MDP has one action set, of size ``n_b``: in A, an *even* action goes left and an *odd* one
  right, so that a uniformly random action still goes left with probability 1/2 (the book's
  epsilon-greedy optimum, epsilon / 2 = 5 % left for epsilon = 0.1, is unchanged). Action 0 is
  "left" and action 1 "right".

References: Sutton & Barto (2018), examples 6.5 and 6.7; van Hasselt (2010), Double
Q-learning.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from rl101 import _checks as ck
from rl101.envs.gridworld import ACTIONS, MOVES, GridMDP
from rl101.envs.tabular import TabularEnv
from rl101.mdp import MDP

__all__ = [
    "WINDY_WIND",
    "MaximizationBiasEnv",
    "WindyGridworldEnv",
    "maximization_bias",
    "windy_gridworld",
]

#: Sutton & Barto's wind strengths, one per column (example 6.5).
WINDY_WIND = (0, 0, 0, 1, 1, 1, 2, 2, 1, 0)


def windy_gridworld(*, wind: Sequence[int] = WINDY_WIND, nrow: int = 7,
                    start: tuple[int, int] = (3, 0), goal: tuple[int, int] = (3, 7),
                    step_reward: float = -1.0) -> GridMDP:
    r"""Sutton & Barto's windy gridworld (example 6.5) as a :class:`~rl101.envs.GridMDP`.

    From cell :math:`(i, j)`, action :math:`a` moves to
    :math:`(\mathrm{clip}(i + \Delta i_a - w_j), \mathrm{clip}(j + \Delta j_a))`, where
    :math:`w_j` is the wind of column :math:`j` (rows count downwards, so the wind lowers the
    row index) and ``clip`` keeps the agent on the grid. Deterministic; every step pays
    ``step_reward`` (-1); the goal is terminal; ``gamma = 1``.

    Parameters
    ----------
    wind : sequence of int
        Upward push of each column (its length is the number of columns).
    nrow : int
        Number of rows.
    start, goal : (row, col)
        Start and goal cells (row 0 at the top).
    step_reward : float
        Reward of every step, the one into the goal included.

    Returns
    -------
    GridMDP
        ``S = nrow * len(wind)`` states (``row * ncol + col``), ``A = 4`` (N, E, S, W).
    """
    w = np.asarray(wind)
    if w.ndim != 1 or w.size == 0 or not np.issubdtype(w.dtype, np.integer) or (w < 0).any():
        raise ValueError(f"wind must be a non-empty sequence of non-negative integers; got "
                         f"{wind!r}")
    nrow = ck.check_positive_int(nrow, "nrow", "windy_gridworld")
    ncol = int(w.size)
    cells = {}
    for name, cell in (("start", start), ("goal", goal)):
        r, c = (int(v) for v in cell)
        if not (0 <= r < nrow and 0 <= c < ncol):
            raise ValueError(f"{name} {cell!r} is outside the {nrow}x{ncol} grid")
        cells[name] = r * ncol + c
    if cells["start"] == cells["goal"]:
        raise ValueError("start and goal must be different cells")
    step_reward = ck.check_number(step_reward, "step_reward")
    S, A = nrow * ncol, len(ACTIONS)
    rows, cols = np.divmod(np.arange(S), ncol)
    P = np.zeros((S, A, S))
    R = np.zeros((S, A, S))
    for a in range(A):
        r2 = np.clip(rows + MOVES[a, 0] - w[cols], 0, nrow - 1)
        c2 = np.clip(cols + MOVES[a, 1], 0, ncol - 1)
        P[np.arange(S), a, r2 * ncol + c2] = 1.0
    R[P > 0] = step_reward
    g = cells["goal"]
    P[g] = 0.0
    P[g, :, g] = 1.0
    R[g] = 0.0
    terminal = np.zeros(S, dtype=bool)
    terminal[g] = True
    initial = np.zeros(S)
    initial[cells["start"]] = 1.0
    grid = [["."] * ncol for _ in range(nrow)]
    grid[start[0]][start[1]] = "S"
    grid[goal[0]][goal[1]] = "G"
    return GridMDP(P, R, 1.0, grid=["".join(row) for row in grid], cell_rewards={"G": 0.0},
                   noise=0.0, living_reward=step_reward, reward_mode="add", terminal=terminal,
                   initial=initial, name="windy")


def maximization_bias(n_b: int = 10, *, mean: float = -0.1, spread: float = 1.0) -> MDP:
    r"""Sutton & Barto's maximization-bias MDP (example 6.7), tabular (see the module notes).

    States ``0 = "A"`` (the start), ``1 = "B"``, ``2 = "end"`` (terminal, reached by going
    right), ``3 = "end (+)"`` and ``4 = "end (-)"`` (terminal, reached from B with reward
    ``mean + spread`` or ``mean - spread``, probability 1/2 each). ``A = n_b`` actions; in
    state A even actions go left (to B), odd ones right (to "end"). ``gamma = 1``.

    :math:`Q^*(A, \text{left}) = \text{mean} = -0.1 < Q^*(A, \text{right}) = 0`.
    """
    n_b = ck.check_positive_int(n_b, "n_b", "maximization_bias")
    if n_b < 2:
        raise ValueError("maximization_bias needs n_b >= 2 actions (A has two: left, right)")
    mean = ck.check_number(mean, "mean")
    spread = ck.check_number(spread, "spread")
    S = 5
    P = np.zeros((S, n_b, S))
    R = np.zeros((S, n_b, S))
    acts = np.arange(n_b)
    P[0, acts % 2 == 0, 1] = 1.0  # left: A -> B
    P[0, acts % 2 == 1, 2] = 1.0  # right: A -> end
    P[1, :, 3] = P[1, :, 4] = 0.5
    R[1, :, 3] = mean + spread
    R[1, :, 4] = mean - spread
    for t in (2, 3, 4):
        P[t, :, t] = 1.0
    terminal = np.array([False, False, True, True, True])
    initial = np.array([1.0, 0, 0, 0, 0])
    actions = ["left", "right", *(f"a{i}" for i in range(2, n_b))]
    return MDP(P, R, 1.0, terminal=terminal, states=["A", "B", "end", "end (+)", "end (-)"],
               actions=actions, initial=initial)


class WindyGridworldEnv(TabularEnv):
    """Sutton & Barto's windy gridworld (example 6.5) as a Gymnasium environment.

    ## Description
    A 7 x 10 grid with an upward wind in the middle columns (:data:`WINDY_WIND`); reach the
    goal from the start. See :func:`windy_gridworld`.

    ## Action Space
    ``Discrete(4)``: ``0 = N, 1 = E, 2 = S, 3 = W``.

    ## Observation Space
    ``Discrete(70)``: ``row * 10 + col``, row 0 at the top.

    ## Starting State
    Row 3, column 0.

    ## Rewards
    -1 per step, undiscounted.

    ## Episode End
    - Termination: the goal (row 3, column 7) is reached; the shortest path is 15 steps.
    - Truncation: ``max_episode_steps`` of the registration (10 000); a policy that pushes
      against an edge never terminates.
    """

    def __init__(self, render_mode: str | None = None, **kwargs) -> None:
        super().__init__(windy_gridworld(**kwargs), render_mode=render_mode)


class MaximizationBiasEnv(TabularEnv):
    """Sutton & Barto's maximization-bias MDP (example 6.7) as a Gymnasium environment.

    ## Description
    Start in A; *left* (even actions) leads to B, *right* (odd actions) ends the episode with
    reward 0; each action of B ends it with reward -0.1 +- 1. See :func:`maximization_bias`.

    ## Action Space
    ``Discrete(n_b)`` (10).

    ## Observation Space
    ``Discrete(5)``: A, B, end, end (+), end (-).

    ## Starting State
    A.

    ## Rewards
    0 except on leaving B: -0.1 + 1 or -0.1 - 1, probability 1/2 each.

    ## Episode End
    - Termination: one of the three end states (one or two steps).
    - Truncation: none needed.
    """

    def __init__(self, render_mode: str | None = None, n_b: int = 10, **kwargs) -> None:
        super().__init__(maximization_bias(n_b, **kwargs), render_mode=render_mode)
