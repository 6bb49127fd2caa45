r"""Sutton & Barto's short corridor with switched actions (example 13.1).

Three non-terminal states in a row and the goal G on the right. Every step costs -1
(:math:`\gamma = 1`). In the first and third states the actions do what they say (``left``
moves left -- or stays put against the left wall --, ``right`` moves right); in the second
state they are **switched** (``right`` moves left, ``left`` moves right). The catch: the agent
cannot tell the states apart (with Sutton & Barto's features
:math:`\mathbf x(x, \text{right}) = (1, 0)^\top`, :math:`\mathbf x(x, \text{left}) = (0, 1)^\top`
every state looks the same), so a policy is one number, the probability :math:`p` of
``right``, the same in every state.

The value of the start state under "right with probability :math:`p`" solves the three
Bellman equations (:func:`corridor_value` does it with chapter 2's linear solve):

.. math:: v_\pi(x_0) = \frac{2 (p - 2)}{p (1 - p)} ,

maximised at :math:`p^* = 2 - \sqrt 2 \approx 0.586` with
:math:`v^* = -(6 + 4\sqrt 2) \approx -11.66`; the best :math:`\epsilon`-greedy policies
(:math:`\epsilon = 0.1`) get only -44 (mostly right, :math:`p = 0.95`) and -82 (mostly left,
:math:`p = 0.05`). A stochastic policy beats every (near-)deterministic one: the point of
the example, and one reason to search the policy directly.

**States** ``0, 1, 2`` (``1`` is the switched one), ``3`` the goal (terminal). **Actions**
``0 = left``, ``1 = right``. Registered as ``rl101/ShortCorridor-v0`` (1,000 steps per
episode at most).

Reference: Sutton & Barto (2018), example 13.1 and figure 13.1.
"""

from __future__ import annotations

import numpy as np

from rl101 import _checks as ck
from rl101.envs.tabular import TabularEnv
from rl101.mdp import MDP

__all__ = ["CORRIDOR_FEATURES", "LEFT", "RIGHT", "ShortCorridorEnv", "corridor_value",
           "short_corridor"]

LEFT, RIGHT = 0, 1

#: Sutton & Barto's features x(x, a) of example 13.1, shape (A, d) = (2, 2): row ``a`` is the
#: feature vector of action ``a`` in every state (left = (0, 1), right = (1, 0)).
CORRIDOR_FEATURES = np.array([[0.0, 1.0], [1.0, 0.0]])


def short_corridor() -> MDP:
    """The short corridor as an :class:`~rl101.mdp.MDP` (``S = 4``, ``A = 2``, ``gamma = 1``,
    start in state 0, state 3 terminal)."""
    S, A = 4, 2
    P = np.zeros((S, A, S))
    P[0, LEFT, 0] = P[0, RIGHT, 1] = 1.0          # against the wall, left stays put
    P[1, LEFT, 2] = P[1, RIGHT, 0] = 1.0          # the switched state
    P[2, LEFT, 1] = P[2, RIGHT, 3] = 1.0
    P[3, :, 3] = 1.0
    R = -1.0 * (P > 0)
    R[3] = 0.0
    terminal = np.array([False, False, False, True])
    initial = np.array([1.0, 0.0, 0.0, 0.0])
    return MDP(P, R, 1.0, terminal=terminal, states=["S", "switched", "third", "G"],
               actions=["left", "right"], initial=initial)


def corridor_value(p_right) -> float:
    r"""The value of the start state when ``right`` is taken with probability ``p_right`` in
    every state, computed with :func:`rl101.dp.policy_evaluation` (the linear solve);
    ``-inf`` at ``p_right`` 0 or 1 (the episode never ends)."""
    from rl101 import dp

    p = ck.check_unit(p_right, "p_right")
    if p in (0.0, 1.0):
        return -np.inf
    mdp = short_corridor()
    policy = np.tile([1.0 - p, p], (4, 1))
    return float(dp.policy_evaluation(mdp, policy)[0])


class ShortCorridorEnv(TabularEnv):
    """Sutton & Barto's short corridor with switched actions (example 13.1).

    ## Description
    Three cells and a goal on the right; in the middle cell the actions are switched. The
    observation is the cell, but the example's agent ignores it (its features are the same in
    every cell): the best policy is stochastic.

    ## Action Space
    ``Discrete(2)``: ``0 = left``, ``1 = right``.

    ## Observation Space
    ``Discrete(4)``: cells ``0, 1, 2`` (``1`` switched) and the goal ``3``.

    ## Starting State
    Cell 0.

    ## Rewards
    -1 per step (undiscounted).

    ## Episode End
    - Termination: the goal is reached.
    - Truncation: after 1,000 steps (``rl101/ShortCorridor-v0``).
    """

    def __init__(self, render_mode: str | None = None) -> None:
        super().__init__(short_corridor(), render_mode=render_mode)
