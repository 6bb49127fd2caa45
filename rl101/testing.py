"""Hypothesis strategies for random MDPs and policies, shared by the test suite and the
exercise notebooks' hidden tests.

Every MDP is drawn through :func:`rl101.mdp.random_mdp` from a seed that hypothesis chooses,
so a failing example shrinks to a small seed and a small MDP and can be replayed exactly.
"""

from __future__ import annotations

import numpy as np
from hypothesis import strategies as st

from rl101.mdp import MDP, random_mdp

__all__ = ["mdps", "episodic_mdps", "policies", "seeds"]

seeds = st.integers(min_value=0, max_value=2**32 - 1)


@st.composite
def mdps(
    draw,
    *,
    min_states: int = 1,
    max_states: int = 8,
    max_actions: int = 4,
    gamma=None,
    sparse=None,
    terminal=None,
) -> MDP:
    """Random MDPs with 1..``max_states`` states and 1..``max_actions`` actions.

    ``gamma``: a fixed value, or drawn in [0, 0.95]. ``sparse``: a fixed bool or drawn.
    ``terminal``: ``True`` forces at least one terminal state, ``False`` none, ``None`` either.
    """
    S = draw(st.integers(min_states, max_states))
    A = draw(st.integers(1, max_actions))
    g = draw(st.sampled_from([0.0, 0.5, 0.9, 0.95]) | st.floats(0.0, 0.95)) if gamma is None \
        else gamma
    is_sparse = draw(st.booleans()) if sparse is None else sparse
    if terminal is None:
        n_term = draw(st.integers(0, max(0, S - 1)))
    elif terminal:
        if S < 2:
            S = 2
        n_term = draw(st.integers(1, S - 1))
    else:
        n_term = 0
    rng = np.random.default_rng(draw(seeds))
    k = draw(st.integers(1, S)) if is_sparse else None
    return random_mdp(S, A, rng, gamma=g, n_successors=k, n_terminal=n_term, sparse=is_sparse)


def episodic_mdps(**kwargs):
    """Random MDPs with ``gamma = 1`` and terminal states reachable from every (s, a)."""
    kwargs.setdefault("min_states", 2)
    return mdps(gamma=1.0, terminal=True, **kwargs)


@st.composite
def policies(draw, mdp: MDP, *, deterministic=None):
    """A random policy for ``mdp``: (S,) ints or (S, A) stochastic rows."""
    S, A = mdp.shape
    rng = np.random.default_rng(draw(seeds))
    det = draw(st.booleans()) if deterministic is None else deterministic
    if det:
        return rng.integers(0, A, size=S)
    w = rng.exponential(size=(S, A))
    return w / w.sum(axis=1, keepdims=True)
