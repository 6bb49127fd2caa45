"""rl101: reference implementations and environments for the rl101 course book.

The library (flat, one module per algorithm family; it ships to students):

* ``rl101.mdp``: finite MDPs (the validated ``MDP`` class, ``from_gymnasium``, ``random_mdp``);
* ``rl101.envs``: the lectures' environments, as MDPs and Gymnasium-registered envs;
* ``rl101.dp``: policy evaluation, policy and value iteration;
* ``rl101.lp``: the MDP as a linear program;
* ``rl101.mc``: Monte Carlo policy evaluation;
* ``rl101.td``: TD(0) and model-based learning from episodes;
* ``rl101.control``: Q-learning, SARSA, expected SARSA;
* ``rl101.traces``: TD(lambda), SARSA(lambda), Watkins's Q(lambda);
* ``rl101.fa``: function approximation (features, tile coding, semi-gradient TD and SARSA, LSTD,
  approximate and fitted Q-iteration, Baird's counterexample and TDC);
* ``rl101.dqn``: deep Q-networks (replay buffers, targets, the DQN loss, training; torch);
* ``rl101.pg``: policy gradients (softmax policies, REINFORCE with and without a baseline, the
  exact gradient of a finite MDP, policy search and the cross-entropy method; torch);
* ``rl101.ac``: actor-critic methods (TD errors, n-step returns, GAE, the actor-critic and PPO
  losses, one-step actor-critic, A2C, PPO, SAC; torch);
* ``rl101.alphazero``: AlphaZero (PUCT search, the policy-value network and its loss, self-play;
  torch); its games and exact solvers are ``rl101.envs.games``;
* ``rl101.schedules``: step-size, exploration and temperature schedules;
* ``rl101.plots``, ``rl101.widgets``: the chapters' figures and interactive explorers;
* ``rl101.grading``: the helpers the exercise notebooks' tests are written with;
* ``rl101.testing``: hypothesis strategies for random MDPs and policies.

Not shipped to students, never imported by the library:

* ``rl101.instructor``: the course tooling (the ``rl101`` command, the pipeline, the grader,
  nbgrader preprocessors, the sandbox, the integrity scan, the Sphinx extension, the chapter
  registry);
* ``rl101.bench``: benchmarks (``python -m rl101.bench``).

``tests/test_layout.py`` checks that this list names exactly the modules that exist.
"""

__version__ = "0.1.0"
