"""The library conventions, checked across modules (DESIGN.md, "Library conventions").

* one error rule: a wrong *type* of argument is a ``TypeError``, a wrong *value* a
  ``ValueError``, in every public function;
* one episode record (:class:`rl101.mc.Episode` is :class:`rl101.td.Episode`);
* one cached, read-only outcome table per MDP, shared by the environments, Monte Carlo and
  sample-based evaluation;
* a public-scipy fallback where the private ``scipy.sparse._sparsetools`` is missing.
"""

from __future__ import annotations

import inspect
import sys

import gymnasium as gym
import numpy as np
import pytest
import scipy.sparse as sp

import rl101.mdp as mdp_module
from rl101 import ac, control, dp, dqn, envs, fa, lp, mc, pg, schedules, td, traces
from rl101 import alphazero as az
from rl101._records import Episode
from rl101.mdp import MDP, random_mdp

LITTLE = envs.little_mdp()
UNIFORM = np.full((3, 3), 1 / 3)
WALK = envs.random_walk(5)
WALK_POLICY = np.full((WALK.n_states, WALK.n_actions), 1 / WALK.n_actions)


def _env():
    return envs.make_env(WALK)


def _rng():
    return np.random.default_rng(0)


# Each entry: (name, call(**overrides)); the base call is valid.
CALLS = {
    "MDP": lambda **kw: MDP(**{"P": LITTLE.dense_P(), "R": LITTLE.dense_R(), "gamma": 0.9, **kw}),
    "random_mdp": lambda **kw: random_mdp(**{"n_states": 4, "n_actions": 2, "rng": _rng(),
                                             **kw}),
    "policy_evaluation": lambda **kw: dp.policy_evaluation(
        **{"mdp": LITTLE, "policy": UNIFORM, **kw}),
    "value_iteration": lambda **kw: dp.value_iteration(**{"mdp": LITTLE, **kw}),
    "policy_iteration": lambda **kw: dp.policy_iteration(**{"mdp": LITTLE, **kw}),
    "stop_threshold": lambda **kw: dp.stop_threshold(**{"gamma": 0.9, "tol": 1e-6, **kw}),
    "solve_lp": lambda **kw: lp.solve_lp(**{"mdp": LITTLE, **kw}),
    "mc_policy_evaluation": lambda **kw: mc.mc_policy_evaluation(
        **{"mdp": LITTLE, "policy": UNIFORM, "n_episodes": 3, "rng": _rng(), **kw}),
    "sample_episodes": lambda **kw: mc.sample_episodes(
        **{"mdp": LITTLE, "policy": UNIFORM, "n_episodes": 3, "rng": _rng(), **kw}),
    "first_visit_mc": lambda **kw: mc.first_visit_mc(
        **{"episodes": [[(0, 0, 1.0)]], "n_states": 3, "gamma": 0.9, **kw}),
    "td0": lambda **kw: td.td0(**{"env": _env(), "policy": WALK_POLICY, "n_episodes": 2,
                                  "gamma": 1.0, "alpha": 0.1, "rng": _rng(), **kw}),
    "td0_update": lambda **kw: td.td0_update(**{"V": np.zeros(3), "s": 0, "r": 1.0, "s2": 1,
                                                "done": False, "alpha": 0.5, "gamma": 0.9,
                                                **kw}),
    "collect_episodes": lambda **kw: td.collect_episodes(
        **{"env": _env(), "policy": WALK_POLICY, "n_episodes": 2, "rng": _rng(), **kw}),
    "record_episodes": lambda **kw: td.record_episodes(
        **{"env": _env(), "policy": WALK_POLICY, "n_episodes": 2, "rng": _rng(), **kw}),
    "sample_based_evaluation": lambda **kw: td.sample_based_evaluation(
        **{"mdp": LITTLE, "policy": UNIFORM, "n_samples": 2, "n_sweeps": 2, "rng": _rng(),
           **kw}),
    "q_learning": lambda **kw: control.q_learning(
        **{"env": _env(), "n_episodes": 2, "gamma": 0.9, "alpha": 0.1, "rng": _rng(), **kw}),
    "sarsa": lambda **kw: control.sarsa(
        **{"env": _env(), "n_episodes": 2, "gamma": 0.9, "alpha": 0.1, "rng": _rng(), **kw}),
    "expected_sarsa": lambda **kw: control.expected_sarsa(
        **{"env": _env(), "n_episodes": 2, "gamma": 0.9, "alpha": 0.1, "rng": _rng(), **kw}),
    "evaluate_policy": lambda **kw: control.evaluate_policy(
        **{"env": _env(), "policy": WALK_POLICY, "n_episodes": 2, "rng": _rng(), **kw}),
    "q_update": lambda **kw: control.q_update(
        **{"Q": np.zeros((3, 2)), "s": 0, "a": 1, "r": 1.0, "s2": 1, "done": False,
           "alpha": 0.5, "gamma": 0.9, **kw}),
    "epsilon_greedy": lambda **kw: control.epsilon_greedy(
        **{"Q_row": np.zeros(3), "epsilon": 0.1, "rng": _rng(), **kw}),
    "softmax_probabilities": lambda **kw: control.softmax_probabilities(
        **{"Q_row": np.zeros(3), "temperature": 1.0, **kw}),
    "td_lambda": lambda **kw: traces.td_lambda(
        **{"env": _env(), "policy": WALK_POLICY, "n_episodes": 2, "gamma": 1.0, "lam": 0.5,
           "alpha": 0.1, "rng": _rng(), **kw}),
    "q_lambda": lambda **kw: traces.q_lambda(
        **{"env": _env(), "n_episodes": 2, "gamma": 0.9, "lam": 0.5, "alpha": 0.1,
           "rng": _rng(), **kw}),
    "sarsa_lambda": lambda **kw: traces.sarsa_lambda(
        **{"env": _env(), "n_episodes": 2, "gamma": 0.9, "lam": 0.5, "alpha": 0.1,
           "rng": _rng(), **kw}),
    "trace_update": lambda **kw: traces.trace_update(
        **{"e": np.zeros(3), "s": 0, "gamma": 0.9, "lam": 0.5, **kw}),
    "linear_decay": lambda **kw: schedules.linear_decay(**{"start": 1.0, "end": 0.1, "n": 10,
                                                           **kw}),
    "gridworld": lambda **kw: envs.gridworld(**{"layout": "book", **kw}),
    "random_walk": lambda **kw: envs.random_walk(**{"n": 5, **kw}),
    "TabularEnv": lambda **kw: envs.TabularEnv(**{"mdp": LITTLE, **kw}),
    "maze_schedule": lambda **kw: envs.maze_schedule(**{"variant": "goal_nearby",
                                                        "switch_episode": 3, **kw}),
    "EnvSchedule": lambda **kw: envs.EnvSchedule(**{"changes": {0: _env()}, **kw}),
    # the deep modules (chapters 7-11): tiny budgets, the base call runs in milliseconds
    "dqn": lambda **kw: dqn.dqn(**{"env": _env(), "n_steps": 2, "rng": _rng(), "hidden": 4,
                                   "learning_starts": 2, **kw}),
    "reinforce": lambda **kw: pg.reinforce(**{"env": _env(), "n_episodes": 1, "rng": _rng(),
                                              "hidden": 4, **kw}),
    "ppo": lambda **kw: ac.ppo(**{"env": _env(), "n_steps": 4, "rng": _rng(), "n_envs": 1,
                                  "rollout": 4, "hidden": 4, **kw}),
    "a2c": lambda **kw: ac.a2c(**{"env": _env(), "n_steps": 4, "rng": _rng(), "n_envs": 1,
                                  "rollout": 4, "hidden": 4, **kw}),
    "one_step_actor_critic": lambda **kw: ac.one_step_actor_critic(
        **{"env": _env(), "n_episodes": 1, "rng": _rng(), "hidden": 4, **kw}),
    "reinforce_with_critic": lambda **kw: ac.reinforce_with_critic(
        **{"env": _env(), "n_episodes": 1, "rng": _rng(), "hidden": 4,
           "episodes_per_update": 1, "critic_epochs": 1, **kw}),
    "sac": lambda **kw: ac.sac(**{"env": gym.make("Pendulum-v1"), "n_steps": 2, "rng": _rng(),
                                  "hidden": 4, "batch_size": 2, "learning_starts": 1, **kw}),
    "alphazero_train": lambda **kw: az.train(**{"game": "tictactoe", "rng": _rng(),
                                                "n_iterations": 1, "games_per_iteration": 1,
                                                "n_simulations": 2, "hidden": 4,
                                                "batch_size": 4, **kw}),
    "semi_gradient_sarsa": lambda **kw: fa.semi_gradient_sarsa(
        **{"env": gym.make("MountainCar-v0"), "tiles": fa.mountain_car_tiles(2, 2),
           "n_episodes": 1, "alpha": 0.1, "rng": _rng(), "max_steps": 3, **kw}),
}

# (function, bad keyword arguments): the wrong *kind* of object -> TypeError
WRONG_TYPE = [
    ("MDP", {"gamma": "high"}),
    ("MDP", {"gamma": None}),
    ("random_mdp", {"rng": 0}),
    ("random_mdp", {"n_states": 4.0}),
    ("policy_evaluation", {"mdp": "little"}),
    ("policy_evaluation", {"mdp": LITTLE, "method": "iterative", "tol": "small"}),
    ("value_iteration", {"mdp": LITTLE.dense_P()}),
    ("value_iteration", {"max_iter": 10.5}),
    ("policy_iteration", {"max_iter": "10"}),
    ("stop_threshold", {"tol": None}),
    ("stop_threshold", {"gamma": "0.9"}),
    ("solve_lp", {"mdp": None}),
    ("mc_policy_evaluation", {"rng": 0}),
    ("mc_policy_evaluation", {"rng": np.random.RandomState(0)}),
    ("mc_policy_evaluation", {"n_episodes": 2.5}),
    ("mc_policy_evaluation", {"n_episodes": True}),
    ("mc_policy_evaluation", {"mdp": _env()}),
    ("mc_policy_evaluation", {"tol": "tiny"}),
    ("sample_episodes", {"rng": 1}),
    ("sample_episodes", {"start": 1.5}),
    ("first_visit_mc", {"n_states": 3.0}),
    ("first_visit_mc", {"gamma": "1"}),
    ("td0", {"rng": 0}),
    ("td0", {"n_episodes": 2.0}),
    ("td0", {"gamma": None}),
    ("td0", {"alpha": "big"}),
    ("td0", {"callback": 3}),
    ("td0", {"env": "rl101/RandomWalk5-v0"}),
    ("td0", {"env": gym.make("CartPole-v1")}),
    ("td0_update", {"s": 0.0}),
    ("collect_episodes", {"rng": 0}),
    ("record_episodes", {"n_episodes": "2"}),
    ("sample_based_evaluation", {"mdp": _env()}),
    ("sample_based_evaluation", {"rng": None}),
    ("q_learning", {"rng": np.random.RandomState(0)}),
    ("q_learning", {"callback": 3}),
    ("q_learning", {"epsilon": "greedy"}),
    ("q_learning", {"Q0": "zeros"}),
    ("sarsa", {"rng": 42}),
    ("expected_sarsa", {"n_episodes": 1.0}),
    ("evaluate_policy", {"rng": 0}),
    ("q_update", {"a": 1.0}),
    ("q_update", {"alpha": "0.5"}),
    ("epsilon_greedy", {"rng": 0}),
    ("softmax_probabilities", {"temperature": "hot"}),
    ("td_lambda", {"rng": 0}),
    ("td_lambda", {"lam": None}),
    ("q_lambda", {"rng": 42}),
    ("sarsa_lambda", {"n_episodes": 2.0}),
    ("trace_update", {"s": "0"}),
    ("linear_decay", {"start": "one"}),
    ("gridworld", {"noise": "some"}),
    ("gridworld", {"layout": 42}),
    ("gridworld", {"rewards": [1.0]}),
    ("random_walk", {"n": 5.0}),
    ("TabularEnv", {"mdp": "book"}),
    ("maze_schedule", {"switch_episode": 3.0}),
    ("EnvSchedule", {"changes": [_env()]}),
    ("EnvSchedule", {"changes": {0: "maze"}}),
    ("dqn", {"env": "CartPole-v1"}),
    ("dqn", {"env": gym.make("Pendulum-v1")}),
    ("dqn", {"rng": 0}),
    ("dqn", {"n_steps": 2.0}),
    ("dqn", {"learning_starts": 1.5}),
    ("dqn", {"callback": 3}),
    ("dqn", {"lr": "fast"}),
    ("reinforce", {"env": "CartPole-v1"}),
    ("reinforce", {"rng": 0}),
    ("reinforce", {"n_episodes": 1.0}),
    ("reinforce", {"callback": 3}),
    ("ppo", {"env": gym.make("Pendulum-v1")}),
    ("ppo", {"rng": 0}),
    ("ppo", {"n_envs": 1.0}),
    ("ppo", {"callback": 3}),
    ("a2c", {"env": None}),
    ("a2c", {"rollout": "5"}),
    ("one_step_actor_critic", {"env": "CartPole-v1"}),
    ("one_step_actor_critic", {"max_steps": 2.5}),
    ("reinforce_with_critic", {"rng": 1}),
    ("reinforce_with_critic", {"episodes_per_update": 1.0}),
    ("sac", {"env": _env()}),
    ("sac", {"rng": 0}),
    ("sac", {"alpha": "auto"}),
    ("sac", {"callback": 3}),
    ("alphazero_train", {"rng": 0}),
    ("alphazero_train", {"games_per_iteration": 1.0}),
    ("alphazero_train", {"lr": "fast"}),
    ("semi_gradient_sarsa", {"rng": 0}),
    ("semi_gradient_sarsa", {"n_episodes": 1.0}),
]

# (function, bad keyword arguments): the right kind with a wrong value -> ValueError
WRONG_VALUE = [
    ("MDP", {"gamma": 1.5}),
    ("MDP", {"gamma": float("nan")}),
    ("MDP", {"P": np.ones((3, 3, 3))}),
    ("MDP", {"R": np.zeros((2, 3))}),
    ("random_mdp", {"n_states": 0}),
    ("policy_evaluation", {"policy": np.ones((3, 2)) / 2}),
    ("policy_evaluation", {"policy": np.ones((3, 3))}),
    ("policy_evaluation", {"method": "exact"}),
    ("policy_evaluation", {"method": "iterative", "tol": 0.0}),
    ("value_iteration", {"tol": -1.0}),
    ("value_iteration", {"stop": "never"}),
    ("value_iteration", {"max_iter": 0}),
    ("stop_threshold", {"gamma": 1.5}),
    ("mc_policy_evaluation", {"n_episodes": 0}),
    ("mc_policy_evaluation", {"tol": 0.0}),
    ("mc_policy_evaluation", {"states": [7]}),
    ("sample_episodes", {"start": 9}),
    ("first_visit_mc", {"gamma": 1.5}),
    ("td0", {"n_episodes": 0}),
    ("td0", {"gamma": 1.01}),
    ("td0", {"alpha": 2.0}),
    ("td0", {"policy": np.ones((7, 3))}),
    ("td0_update", {"s": 3}),
    ("sample_based_evaluation", {"n_samples": 0}),
    ("q_learning", {"epsilon": -0.1}),
    ("q_learning", {"exploration": "ucb"}),
    ("q_learning", {"Q0": np.zeros((2, 2))}),
    ("q_update", {"a": 2}),
    ("softmax_probabilities", {"temperature": 0.0}),
    ("td_lambda", {"lam": 2.0}),
    ("q_lambda", {"traces": "dutch"}),
    ("trace_update", {"kind": "dutch"}),
    ("gridworld", {"noise": 1.5}),
    ("gridworld", {"layout": "nowhere"}),
    ("random_walk", {"n": 0}),
    ("TabularEnv", {"render_mode": "human"}),
    ("maze_schedule", {"switch_episode": 0}),
    ("EnvSchedule", {"changes": {}}),
    ("dqn", {"n_steps": 0}),
    ("dqn", {"gamma": 1.5}),
    ("dqn", {"learning_starts": -1}),
    ("dqn", {"final_epsilon": 1.5}),
    ("dqn", {"loss": "l1"}),
    ("dqn", {"lr": 0.0}),
    ("reinforce", {"n_episodes": 0}),
    ("reinforce", {"beta": -1.0}),
    ("ppo", {"clip": 2.0}),
    ("ppo", {"n_envs": 0}),
    ("a2c", {"gamma": -0.1}),
    ("one_step_actor_critic", {"max_steps": 0}),
    ("one_step_actor_critic", {"lr_actor": 0.0}),
    ("reinforce_with_critic", {"critic_epochs": 0}),
    ("sac", {"alpha": -0.1}),
    ("sac", {"tau": 1.5}),
    ("sac", {"learning_starts": -1}),
    ("alphazero_train", {"games_per_iteration": 0}),
    ("alphazero_train", {"n_iterations": 0}),
    ("alphazero_train", {"c": -1.0}),
    ("semi_gradient_sarsa", {"n_episodes": 0}),
    ("semi_gradient_sarsa", {"gamma": 2.0}),
]


def _id(case) -> str:
    name, kwargs = case
    return f"{name}-{','.join(f'{k}={v!r}'[:30] for k, v in kwargs.items())}"


def test_every_base_call_is_valid():
    for name, call in CALLS.items():
        call()  # raises nothing
        assert name


@pytest.mark.parametrize("case", WRONG_TYPE, ids=[_id(c) for c in WRONG_TYPE])
def test_a_wrong_type_is_a_type_error(case):
    name, kwargs = case
    with pytest.raises(TypeError) as info:
        CALLS[name](**kwargs)
    # ours, naming the argument or what was expected; not a TypeError from deep inside
    message = str(info.value)
    expected = (*kwargs, "MDP", "Env", "Discrete", "mapping", "number", "integer", "layout")
    assert any(word in message for word in expected), message


@pytest.mark.parametrize("case", WRONG_VALUE, ids=[_id(c) for c in WRONG_VALUE])
def test_a_wrong_value_is_a_value_error(case):
    name, kwargs = case
    with pytest.raises(ValueError) as info:
        CALLS[name](**kwargs)
    assert not isinstance(info.value, TypeError)


def test_the_cases_cover_every_module():
    modules = {CALLS[name].__code__.co_names[0] if name not in ("MDP", "random_mdp") else "mdp"
               for name, _ in WRONG_TYPE}
    assert {"mdp", "dp", "lp", "mc", "td", "control", "traces", "schedules", "envs", "dqn",
            "pg", "ac", "az", "fa"} <= modules


# -- names ----------------------------------------------------------------------------------
def test_one_tolerance_name_and_n_episodes_everywhere():
    """``tol`` is the stopping tolerance's one name; ``n_episodes`` is always a count of
    whole episodes, keyword-only, in every sampling or learning function."""
    for fn in (dp.policy_evaluation, dp.policy_iteration, dp.value_iteration,
               mc.mc_policy_evaluation):
        params = inspect.signature(fn).parameters
        assert "tol" in params and "eps" not in params, fn.__name__
    for fn in (mc.mc_policy_evaluation, mc.sample_episodes, td.td0, td.collect_episodes,
               td.record_episodes, control.q_learning, control.sarsa, control.expected_sarsa,
               control.evaluate_policy, traces.td_lambda, traces.q_lambda,
               traces.sarsa_lambda):
        p = inspect.signature(fn).parameters["n_episodes"]
        assert p.kind is inspect.Parameter.KEYWORD_ONLY, fn.__name__


def test_n_episodes_counts_episodes():
    env = _env()
    eps = td.record_episodes(env, WALK_POLICY, n_episodes=7, rng=_rng())
    assert len(eps) == 7
    assert len(control.q_learning(env, n_episodes=7, gamma=1.0, alpha=0.1,
                                  rng=_rng()).history) == 7
    assert len(control.evaluate_policy(env, WALK_POLICY, n_episodes=7, rng=_rng())) == 7
    assert len(mc.sample_episodes(WALK, WALK_POLICY, n_episodes=7, rng=_rng())) == 7
    seen = []
    traces.td_lambda(env, WALK_POLICY, n_episodes=7, gamma=1.0, lam=0.5, alpha=0.1,
                     rng=_rng(), callback=lambda ep, V: seen.append(ep))
    assert seen == list(range(7))


# -- one episode record ---------------------------------------------------------------------
def test_one_episode_record():
    assert mc.Episode is td.Episode is Episode
    (ep,) = mc.sample_episodes(WALK, WALK_POLICY, n_episodes=1, rng=_rng(), max_steps=None)
    assert ep.terminated is True and WALK.terminal[ep.states[-1]]
    (cut,) = mc.sample_episodes(WALK, WALK_POLICY, n_episodes=1, rng=_rng(), start=2,
                                max_steps=1)
    assert cut.terminated is False and len(cut.actions) == 1
    (rec,) = td.record_episodes(_env(), WALK_POLICY, n_episodes=1, rng=_rng())
    assert isinstance(rec, Episode) and rec.terminated
    assert len(rec.states) == len(rec.actions) + 1 == len(rec.rewards) + 1


def test_collect_episodes_is_record_episodes_as_transitions():
    recorded = td.record_episodes(_env(), WALK_POLICY, n_episodes=20, rng=np.random.default_rng(3))
    collected = td.collect_episodes(_env(), WALK_POLICY, n_episodes=20,
                                    rng=np.random.default_rng(3))
    assert collected == [ep.transitions() for ep in recorded]
    for ep, tr in zip(recorded, collected, strict=True):
        back = Episode.from_transitions(tr)
        np.testing.assert_array_equal(back.states, ep.states)
        np.testing.assert_array_equal(back.actions, ep.actions)
        np.testing.assert_allclose(back.rewards, ep.rewards)
        assert back.terminated == ep.terminated
    # the learners of model and values read either form identically
    for a, b in zip(td.model_based(recorded, WALK.n_states, WALK.n_actions),
                    td.model_based(collected, WALK.n_states, WALK.n_actions), strict=True):
        np.testing.assert_array_equal(a, b)
    np.testing.assert_array_equal(mc.first_visit_mc(recorded, WALK.n_states, gamma=1.0),
                                  mc.first_visit_mc([[t[:3] for t in e] for e in collected],
                                                    WALK.n_states, gamma=1.0))


def test_from_transitions_rejects_gaps():
    with pytest.raises(ValueError, match="transition 0 ends in 1"):
        Episode.from_transitions([(0, 0, 0.0, 1), (2, 0, 0.0, 3)])


# -- the outcome table ----------------------------------------------------------------------
def test_outcome_table_is_cached_and_matches_the_model():
    for mdp in (LITTLE, envs.gridworld("book"),
                random_mdp(300, 3, np.random.default_rng(1), n_successors=4, sparse=True)):
        out = mdp.outcomes
        assert mdp.outcomes is out  # computed once
        S, A = mdp.shape
        P = mdp.dense_P().reshape(S * A, S)
        R = mdp.dense_R().reshape(S * A, S)
        rows = np.repeat(np.arange(S * A), np.diff(out.indptr))
        np.testing.assert_array_equal(out.row, rows)
        np.testing.assert_allclose(out.prob, P[rows, out.next_state])
        np.testing.assert_allclose(out.reward, R[rows, out.next_state])
        assert np.all(out.prob > 0) and np.count_nonzero(P) == len(out.prob)
        last = out.indptr[1:] - 1
        np.testing.assert_array_equal(out.cum[last], 1.0)
        np.testing.assert_allclose(np.diff(np.concatenate([[0.0], out.cum]))[
            np.setdiff1d(np.arange(len(out.cum)), out.indptr[:-1])],
            out.prob[np.setdiff1d(np.arange(len(out.cum)), out.indptr[:-1])], atol=1e-12)
        for a in out:
            assert not a.flags.writeable


def test_the_samplers_share_the_table():
    mdp = envs.gridworld("book")
    env = envs.make_env(mdp)
    assert env._outcomes is mdp.outcomes
    assert envs.make_env(mdp)._outcomes is mdp.outcomes  # a second env reuses it
    assert mdp.with_gamma(0.5).outcomes is mdp.outcomes  # shared, not rebuilt
    assert type(mdp.with_gamma(0.5)) is type(mdp)


def test_an_mdp_is_effectively_immutable():
    P, R = LITTLE.dense_P(), LITTLE.dense_R()
    mdp = MDP(P, R, 0.9)
    before = mdp.outcomes.prob.copy()
    P[0, 0] = [0.0, 0.0, 1.0]  # the caller's array changes; the MDP's copy does not
    np.testing.assert_array_equal(mdp.outcomes.prob, before)
    np.testing.assert_array_equal(mdp.dense_P()[0, 0], LITTLE.dense_P()[0, 0])
    for a in (mdp.P, mdp.R, mdp.r, mdp.terminal, mdp.initial):
        with pytest.raises(ValueError, match="read-only"):
            a[0] = 0
    fresh = mdp.dense_P()
    fresh[0] = 0.0  # dense_P() is the caller's own copy
    assert mdp.P[0].sum() > 0
    sparse = random_mdp(50, 2, np.random.default_rng(0), n_successors=3, sparse=True)
    with pytest.raises(ValueError, match="read-only"):
        sparse.P.data[0] = 0.5


# -- the private scipy kernel and its fallback -----------------------------------------------
def test_sparse_backup_falls_back_without_the_private_kernel(monkeypatch):
    mdp = random_mdp(3000, 3, np.random.default_rng(2), n_successors=5, n_terminal=2,
                     sparse=True)
    assert mdp.sparse
    V = np.random.default_rng(3).normal(size=mdp.n_states)
    fast = mdp.backup(V).copy()
    sol_fast = dp.value_iteration(mdp, tol=1e-8)

    monkeypatch.setitem(sys.modules, "scipy.sparse._sparsetools", None)  # import fails
    assert mdp_module._load_csr_matvec() is None
    monkeypatch.setattr(mdp_module, "_CSR_MATVEC", None)
    slow = mdp.backup(V)
    np.testing.assert_allclose(slow, fast, rtol=1e-13, atol=1e-13)
    np.testing.assert_allclose(slow, mdp.r + mdp.gamma * (mdp.P_flat @ V).reshape(mdp.shape),
                               rtol=1e-13, atol=1e-13)
    sol_slow = dp.value_iteration(mdp, tol=1e-8)
    np.testing.assert_allclose(sol_slow.V, sol_fast.V, rtol=1e-12, atol=1e-12)
    np.testing.assert_array_equal(sol_slow.pi, sol_fast.pi)
    assert sol_slow.info["n_iter"] == sol_fast.info["n_iter"]


def test_sparse_backup_survives_a_changed_private_signature(monkeypatch):
    mdp = random_mdp(2500, 2, np.random.default_rng(4), n_successors=3, sparse=True)
    V = np.arange(mdp.n_states, dtype=float)
    expected = mdp.backup(V).copy()

    def changed(*args):
        raise TypeError("csr_matvec() takes 8 arguments")

    monkeypatch.setattr(mdp_module, "_CSR_MATVEC", changed)
    np.testing.assert_allclose(mdp.backup(V), expected, rtol=1e-13, atol=1e-13)
    assert mdp_module._CSR_MATVEC is None  # switched to public scipy for good
    assert sp.issparse(mdp.P)


# -- the deep layer: one definition of each shared piece, and every piece guarded ------------
def _public_objects(module):
    """(name, object) for every rl101-authored function or class a module exports."""
    for name in getattr(module, "__all__", ()):
        obj = getattr(module, name)
        if (inspect.isfunction(obj) or inspect.isclass(obj)) and \
                getattr(obj, "__module__", "").startswith("rl101."):
            yield name, obj


def test_every_reference_name_is_guarded_where_it_is_defined():
    """A student's call into a reference function raises during grading only if the module
    that *defines* it is a reference module (the guard walks each module's own functions): a
    name moved into a shared module (``_deep``, ``_units``) or into a sub-module of a split
    package must stay covered. Whatever the grading kernel withholds (the kernel view) the
    guard covers too; records and helpers of non-reference modules (``_records.Episode``,
    ``mdp.MDP``) are neither."""
    import importlib

    from rl101 import grading
    from rl101.instructor import kernel_view

    refs = grading.REFERENCE_MODULES
    checked = 0
    for m in refs:
        module = importlib.import_module(m)
        for name, obj in _public_objects(module):
            home = obj.__module__
            if not kernel_view._withheld(home.removeprefix("rl101.")):
                continue
            checked += 1
            covered = any(home == r or home.startswith(r + ".") for r in refs)
            assert covered, f"{m}.{name} is defined in {home}, which the grading guard skips"
    # the deep layer is among them (the test would pass vacuously if nothing were withheld)
    assert checked > 100
    for name in ("QNetwork", "polyak_update", "ReplayBuffer", "evaluate"):
        assert kernel_view._withheld(getattr(dqn, name).__module__.removeprefix("rl101."))
    assert kernel_view._withheld(pg.returns_to_go.__module__.removeprefix("rl101."))


def test_one_definition_of_each_shared_piece():
    """The deep modules re-export the shared layer's objects instead of redefining them."""
    from rl101 import _deep, _units

    assert fa.OneHot is _units.OneHot
    assert pg.returns_to_go is _units.returns_to_go
    for module in (pg, ac, dqn):
        assert module.HISTORY_DTYPE is _deep.HISTORY_DTYPE
    assert pg.value_loss is ac.value_loss is _deep.value_loss
    assert ac.MLP is _deep.MLP and issubclass(dqn.QNetwork, _deep.MLP)
    assert dqn.ReplayBuffer is _deep.ReplayBuffer and dqn.evaluate is ac.evaluate
    for module in (dqn, pg, ac, az):
        assert module.Trained is _deep.Trained, module.__name__
    assert issubclass(dqn.ReplayBuffer, _deep.Ring)


def test_the_kernel_view_withholds_every_file_of_the_deep_packages(tmp_path):
    """The grading kernel's copy of rl101 replaces every function body of the reference
    modules by a raise: for the split packages (fa/, ac/, alphazero/) that is every file, and
    the shared layers (_deep.py, _units.py) too. Checked on the built view's sources."""
    import ast
    from pathlib import Path

    from rl101.instructor import kernel_view

    kernel_view.build(kernel_view.package_dir(), tmp_path / "rl101")
    view = tmp_path / "rl101"
    files = [p for pkg in ("fa", "ac", "alphazero") for p in (view / pkg).glob("*.py")]
    files += [view / "_deep.py", view / "_units.py"]
    assert len(files) >= 16
    n_functions = 0
    for path in files:
        for node in ast.walk(ast.parse(Path(path).read_text())):
            if isinstance(node, ast.FunctionDef):
                n_functions += 1
                body = [s for s in node.body if not (isinstance(s, ast.Expr) and
                                                     isinstance(s.value, ast.Constant))]
                assert len(body) == 1 and isinstance(body[0], ast.Raise), \
                    f"{path.name}: {node.name} keeps its body in the kernel view"
    assert n_functions > 100
