r"""The SCOOL deck's two small MDPs: "my little MDP" and "21 with a dice".

Both are returned as :class:`~rl101.mdp.MDP` objects by :func:`little_mdp` and :func:`dice21`,
and as Gymnasium environments by :class:`LittleMDPEnv` and :class:`Dice21Env` (registered as
``rl101/LittleMDP-v0`` and ``rl101/Dice21-v0``).
"""

from __future__ import annotations

import numpy as np

from rl101.envs.tabular import TabularEnv
from rl101.mdp import MDP

__all__ = ["ROLL", "STOP", "Dice21Env", "LittleMDPEnv", "dice21", "little_mdp"]

ROLL = 0
STOP = 1


def little_mdp() -> MDP:
    r"""The running example of the SCOOL deck ("my little MDP"): 3 states, 3 actions.

    States ``0, 1, 2``; actions labelled ``"a", "b", "c"`` (indices 0, 1, 2); transitions are
    deterministic; every transition returns 0 except the transition from 2 to 0, which returns
    1; :math:`\gamma = 0.9`. There is no terminal state (a continuing task).

    ====== ======= ======= =======
    state  a       b       c
    ====== ======= ======= =======
    0      -> 1    -> 0    -> 0
    1      -> 2    -> 1    -> 0
    2      -> 0    -> 2    -> 2
    ====== ======= ======= =======

    Provenance: the deck spells out state 0's transitions (``P(0, a, 1) = P(0, b, 0) =
    P(0, c, 0) = 1``, in its expansion of :math:`V^\pi(0)`); its figure with the other arrows is
    lost in the text version. The rows of states 1 and 2 are fixed, up to a relabelling of
    the actions, by the linear system the deck writes for the uniform policy,

    .. math::

        \begin{pmatrix} 0.4 & -0.3 & 0 \\ -0.3 & 0.7 & -0.3 \\ -0.3 & 0 & 0.4 \end{pmatrix}
        V^\pi = \begin{pmatrix} 0 \\ 0 \\ 1/3 \end{pmatrix},
        \qquad V^\pi \approx (0.61, 0.82, 1.29),

    i.e. :math:`(I - \gamma P^\pi) V^\pi = r^\pi`: from 1 one action leads to each state, from 2
    one action leads to 0 (paying 1) and two stay in 2.

    Returns
    -------
    MDP
        ``P`` and ``R`` of shape ``(3, 3, 3)``, ``gamma = 0.9``, initial state uniform.
    """
    nxt = np.array([[1, 0, 0], [2, 1, 0], [0, 2, 2]])  # nxt[s, a]
    S, A = nxt.shape
    P = np.zeros((S, A, S))
    P[np.arange(S)[:, None], np.arange(A)[None, :], nxt] = 1.0
    R = np.zeros((S, A, S))
    R[2, :, 0] = 1.0  # only action "a" goes from 2 to 0; R is 0 where P is 0 elsewhere
    R *= P > 0
    return MDP(P, R, 0.9, states=[0, 1, 2], actions=["a", "b", "c"])


def dice21() -> MDP:
    r""""21 with a dice", the SCOOL deck's exercise, as an episodic MDP with :math:`\gamma = 1`.

    Rules (from the deck): roll a six-sided dice, its face is your initial score; then
    repeatedly either roll again, adding the face to your score, or stop. We complete them
    with the usual reading of "21": stopping pays your score, and a score above 21 is a bust
    that ends the game with nothing.

    States: ``0..20`` are the scores ``1..21`` (state = score - 1, labelled ``"score 5"``),
    state ``21`` is the terminal state ``"end"``.
    Actions: ``0 = "roll"`` (:data:`ROLL`), ``1 = "stop"`` (:data:`STOP`).
    Transitions and rewards, from score :math:`s`:

    * roll: each face :math:`k = 1..6` with probability 1/6 leads to score :math:`s + k`, or to
      ``"end"`` if :math:`s + k > 21`; reward 0;
    * stop: leads to ``"end"`` with reward :math:`s`.

    The initial state is uniform over scores 1..6 (the first roll).

    Returns
    -------
    MDP
        ``P`` and ``R`` of shape ``(22, 2, 22)``, ``gamma = 1``, ``terminal[21] = True``.
    """
    n_scores, end = 21, 21
    S, A = n_scores + 1, 2
    P = np.zeros((S, A, S))
    R = np.zeros((S, A, S))
    score = np.arange(1, n_scores + 1)  # score of state s = s + 1
    for k in range(1, 7):  # vectorised over scores, one pass per face
        nxt = score + k  # the new score
        s2 = np.where(nxt > n_scores, end, nxt - 1)
        np.add.at(P, (score - 1, ROLL, s2), 1.0 / 6.0)
    P[score - 1, STOP, end] = 1.0
    R[score - 1, STOP, end] = score
    P[end, :, end] = 1.0
    initial = np.zeros(S)
    initial[:6] = 1.0 / 6.0
    states = [f"score {s}" for s in score] + ["end"]
    terminal = np.zeros(S, dtype=bool)
    terminal[end] = True
    return MDP(P, R, 1.0, terminal=terminal, states=states, actions=["roll", "stop"],
               initial=initial)


class LittleMDPEnv(TabularEnv):
    """The SCOOL deck's "little MDP" as a Gymnasium environment (``rl101/LittleMDP-v0``).

    ## Description
    Three states ``0, 1, 2`` and three actions ``a, b, c`` with deterministic transitions
    (see :func:`little_mdp`). The task is continuing: there is no terminal state, so the
    registered environment truncates episodes after 100 steps.

    ## Action Space
    ``Discrete(3)``: ``0 = "a"``, ``1 = "b"``, ``2 = "c"``.

    ## Observation Space
    ``Discrete(3)``: the state index.

    ## Starting State
    Uniform over the three states.

    ## Rewards
    1 for the transition from state 2 to state 0 (action ``a``), 0 for every other.

    ## Episode End
    - Termination: never.
    - Truncation: 100 steps (``max_episode_steps`` of the registration).

    ## Arguments
    ``gym.make("rl101/LittleMDP-v0", render_mode=None)``; the discount of the deck is 0.9
    (``env.unwrapped.mdp.gamma``).
    """

    def __init__(self, render_mode: str | None = None) -> None:
        super().__init__(little_mdp(), render_mode=render_mode)


class Dice21Env(TabularEnv):
    """ "21 with a dice" as a Gymnasium environment (``rl101/Dice21-v0``).

    ## Description
    The first roll of a six-sided dice sets the score; then the player repeatedly rolls
    again (adding the face) or stops. Stopping pays the score; going above 21 is a bust.

    ## Action Space
    ``Discrete(2)``: ``0 = "roll"``, ``1 = "stop"``.

    ## Observation Space
    ``Discrete(22)``: state ``s`` in ``0..20`` is the score ``s + 1``; state 21 is ``"end"``.

    ## Starting State
    Uniform over scores 1..6 (states 0..5).

    ## Rewards
    - stop: the current score;
    - roll: 0 (including a bust).

    ## Episode End
    - Termination: the player stops, or a roll takes the score above 21.
    - Truncation: none needed, an episode lasts at most 21 steps.

    ## Arguments
    ``gym.make("rl101/Dice21-v0", render_mode=None)``; undiscounted (``gamma = 1``).
    """

    def __init__(self, render_mode: str | None = None) -> None:
        super().__init__(dice21(), render_mode=render_mode)
