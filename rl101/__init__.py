"""rl101: reference implementations and environments for the rl101 course book.

Submodules: ``mdp`` (finite MDPs), ``envs`` (the lectures' environments, gymnasium-registered),
``dp`` (policy evaluation, policy and value iteration), ``lp`` (linear programming),
``mc`` (Monte Carlo evaluation), ``grading`` (helpers for the exercise notebooks' tests).
"""

__version__ = "0.1.0"
