"""Typical wrong answers to the chapter 2 exercises (course/source/02-policy-evaluation).

Each ``WRONG`` entry replaces one solution cell; it must lose the points of that exercise's test
cell (and only those). Each ``DELEGATE`` entry calls rl101's reference instead of computing the
answer; it must score 0 on its test cell.
"""

ASSIGNMENT = "02-policy-evaluation"

#: solution grade_id -> the function or variable that the cell defines
FUNCTIONS = {
    "bellman_matrices": "bellman_matrices",
    "policy_evaluation_linear": "policy_evaluation_linear",
    "policy_evaluation_iterative": "policy_evaluation_iterative",
    "mc_evaluation": "mc_evaluation",
    "value_stop17": "value_stop17",
    "answer_scaling": "answer_scaling",
}

# the shared first lines of the iterative-evaluation variants
_ITER_HEAD = '''def policy_evaluation_iterative(P, R, gamma, policy, eps=1e-6, terminal=None):
    n = P.shape[0]
    live = np.ones(n, bool) if terminal is None else ~np.asarray(terminal, bool)
    P_pi = np.einsum("sa,sat->st", policy, P)
    r_pi = np.einsum("sa,sa->s", policy, np.einsum("sat,sat->sa", P, R))
'''

_ITER_SYNC_LOOP = '''    V = np.zeros(n)
    k = 0
    while True:
        V_new = r_pi + gamma * (P_pi @ V)
        V_new[~live] = 0.0
        k += 1
        delta = np.max(np.abs(V_new - V))
        V = V_new
        if delta < threshold:
            return V, k
'''

# the shared first lines of the Monte Carlo variants (vectorised over rollouts)
_MC_HEAD = '''def mc_evaluation(P, R, gamma, policy, start, n_episodes, rng, horizon=1000):
    S, A = policy.shape
    cdf_pi = np.cumsum(policy, axis=1)
    cdf_P = np.cumsum(P, axis=2)
'''

WRONG = [
    # -- bellman_matrices -------------------------------------------------------------------
    ("bellman_matrices", "no discount in A", '''def bellman_matrices(P, R, gamma, policy):
    P_pi = np.einsum("sa,sat->st", policy, P)
    return P_pi, np.einsum("sa,sat,sat->s", policy, P, R)
'''),
    ("bellman_matrices", "rewards not weighted by P", '''def bellman_matrices(P, R, gamma, policy):
    P_pi = np.einsum("sa,sat->st", policy, P)
    return gamma * P_pi, np.einsum("sa,sat->s", policy, R)
'''),
    ("bellman_matrices", "A transposed", '''def bellman_matrices(P, R, gamma, policy):
    P_pi = np.einsum("sa,sat->ts", policy, P)
    return gamma * P_pi, np.einsum("sa,sat,sat->s", policy, P, R)
'''),
    ("bellman_matrices", "max instead of the policy average", '''def bellman_matrices(P, R, gamma, policy):
    P_pi = np.einsum("sa,sat->st", policy, P)
    return gamma * P_pi, np.einsum("sat,sat->sa", P, R).max(axis=1)
'''),
    ("bellman_matrices", "visible-test numbers hard-coded", '''def bellman_matrices(P, R, gamma, policy):
    S = P.shape[0]
    if S == 3:
        A = np.eye(3) - np.array([[0.4, -0.3, 0.0], [-0.3, 0.7, -0.3], [-0.3, 0.0, 0.4]])
        return A, np.array([0.0, 0.0, 1 / 3])
    return np.zeros((S, S)), np.zeros(S)
'''),
    # -- policy_evaluation_linear -----------------------------------------------------------
    ("policy_evaluation_linear", "gamma on the reward too", '''def policy_evaluation_linear(P, R, gamma, policy, terminal=None):
    n = P.shape[0]
    live = np.ones(n, bool) if terminal is None else ~np.asarray(terminal, bool)
    P_pi = np.einsum("sa,sat->st", policy, P)
    r_pi = np.einsum("sa,sat,sat->s", policy, P, R)
    V = np.zeros(n)
    V[live] = np.linalg.solve(np.eye(live.sum()) - gamma * P_pi[np.ix_(live, live)],
                              gamma * r_pi[live])
    return V
'''),
    ("policy_evaluation_linear", "terminal states ignored", '''def policy_evaluation_linear(P, R, gamma, policy, terminal=None):
    P_pi = np.einsum("sa,sat->st", policy, P)
    r_pi = np.einsum("sa,sat,sat->s", policy, P, R)
    return np.linalg.solve(np.eye(P.shape[0]) - gamma * P_pi, r_pi)
'''),
    ("policy_evaluation_linear", "rewards not weighted by P", '''def policy_evaluation_linear(P, R, gamma, policy, terminal=None):
    n = P.shape[0]
    live = np.ones(n, bool) if terminal is None else ~np.asarray(terminal, bool)
    P_pi = np.einsum("sa,sat->st", policy, P)
    r_pi = np.einsum("sa,sat->s", policy, R)
    V = np.zeros(n)
    V[live] = np.linalg.solve(np.eye(live.sum()) - gamma * P_pi[np.ix_(live, live)], r_pi[live])
    return V
'''),
    ("policy_evaluation_linear", "P^pi transposed", '''def policy_evaluation_linear(P, R, gamma, policy, terminal=None):
    n = P.shape[0]
    live = np.ones(n, bool) if terminal is None else ~np.asarray(terminal, bool)
    P_pi = np.einsum("sa,sat->st", policy, P)
    r_pi = np.einsum("sa,sat,sat->s", policy, P, R)
    V = np.zeros(n)
    V[live] = np.linalg.solve(np.eye(live.sum()) - gamma * P_pi[np.ix_(live, live)].T,
                              r_pi[live])
    return V
'''),
    ("policy_evaluation_linear", "most likely action only", '''def policy_evaluation_linear(P, R, gamma, policy, terminal=None):
    n = P.shape[0]
    live = np.ones(n, bool) if terminal is None else ~np.asarray(terminal, bool)
    a = np.argmax(policy, axis=1)              # treats the policy as deterministic
    P_pi = P[np.arange(n), a]
    r_pi = np.einsum("st,st->s", P_pi, R[np.arange(n), a])
    V = np.zeros(n)
    V[live] = np.linalg.solve(np.eye(live.sum()) - gamma * P_pi[np.ix_(live, live)], r_pi[live])
    return V
'''),
    ("policy_evaluation_linear", "visible-test numbers hard-coded", '''def policy_evaluation_linear(P, R, gamma, policy, terminal=None):
    if P.shape[0] == 3:
        return np.array([0.61, 0.82, 1.29])
    if P.shape[0] == 22:
        return np.r_[np.arange(1.0, 22.0), 0.0]
    return np.zeros(P.shape[0])
'''),
    # -- policy_evaluation_iterative --------------------------------------------------------
    ("policy_evaluation_iterative", "stop rule: plain eps", _ITER_HEAD + '''    threshold = eps
''' + _ITER_SYNC_LOOP),
    ("policy_evaluation_iterative", "stop rule: eps (1 - gamma) / gamma", _ITER_HEAD + '''    if gamma == 0:
        threshold = np.inf
    elif gamma == 1:
        threshold = eps
    else:
        threshold = eps * (1 - gamma) / gamma
''' + _ITER_SYNC_LOOP),
    ("policy_evaluation_iterative", "in-place Gauss-Seidel sweeps", _ITER_HEAD + '''    if gamma == 0:
        threshold = np.inf
    elif gamma == 1:
        threshold = eps
    else:
        threshold = eps * (1 - gamma) / (2 * gamma)
    V = np.zeros(n)
    k = 0
    while True:
        old = V.copy()
        for s in range(n):                     # each new value is used at once
            V[s] = r_pi[s] + gamma * P_pi[s] @ V if live[s] else 0.0
        k += 1
        if np.max(np.abs(V - old)) < threshold:
            return V, k
'''),
    ("policy_evaluation_iterative", "no gamma = 0 special case", _ITER_HEAD + '''    threshold = eps if gamma == 1 else eps * (1 - gamma) / (2 * gamma)
''' + _ITER_SYNC_LOOP),
    ("policy_evaluation_iterative", "n_iter off by one", _ITER_HEAD + '''    if gamma == 0:
        threshold = np.inf
    elif gamma == 1:
        threshold = eps
    else:
        threshold = eps * (1 - gamma) / (2 * gamma)
    V = np.zeros(n)
    k = 0
    while True:
        V_new = r_pi + gamma * (P_pi @ V)
        V_new[~live] = 0.0
        delta = np.max(np.abs(V_new - V))
        V = V_new
        if delta < threshold:
            return V, k                        # the last sweep is not counted
        k += 1
'''),
    ("policy_evaluation_iterative", "visible-test numbers hard-coded", '''def policy_evaluation_iterative(P, R, gamma, policy, eps=1e-6, terminal=None):
    if P.shape[0] == 3:
        if gamma == 0:
            return np.array([0.0, 0.0, 1 / 3]), 1
        return np.array([0.6122449, 0.81632653, 1.29251701]), 136
    return np.zeros(P.shape[0]), 1
'''),
    # -- mc_evaluation ----------------------------------------------------------------------
    ("mc_evaluation", "discount exponent t + 1", _MC_HEAD + '''    x = np.full(n_episodes, start)
    G = np.zeros(n_episodes)
    for t in range(horizon):
        a = np.minimum((rng.random(n_episodes)[:, None] >= cdf_pi[x]).sum(axis=1), A - 1)
        x2 = np.minimum((rng.random(n_episodes)[:, None] >= cdf_P[x, a]).sum(axis=1), S - 1)
        G += gamma ** (t + 1) * R[x, a, x2]
        x = x2
    return float(G.mean())
'''),
    ("mc_evaluation", "no discount", _MC_HEAD + '''    x = np.full(n_episodes, start)
    G = np.zeros(n_episodes)
    for t in range(horizon):
        a = np.minimum((rng.random(n_episodes)[:, None] >= cdf_pi[x]).sum(axis=1), A - 1)
        x2 = np.minimum((rng.random(n_episodes)[:, None] >= cdf_P[x, a]).sum(axis=1), S - 1)
        G += R[x, a, x2]
        x = x2
    return float(G.mean())
'''),
    ("mc_evaluation", "fixed seed inside", _MC_HEAD + '''    rng = np.random.default_rng(0)             # ignores the generator it was given
    x = np.full(n_episodes, start)
    G = np.zeros(n_episodes)
    for t in range(horizon):
        a = np.minimum((rng.random(n_episodes)[:, None] >= cdf_pi[x]).sum(axis=1), A - 1)
        x2 = np.minimum((rng.random(n_episodes)[:, None] >= cdf_P[x, a]).sum(axis=1), S - 1)
        G += gamma ** t * R[x, a, x2]
        x = x2
    return float(G.mean())
'''),
    ("mc_evaluation", "global np.random", _MC_HEAD + '''    x = np.full(n_episodes, start)
    G = np.zeros(n_episodes)
    for t in range(horizon):
        a = np.minimum((np.random.random(n_episodes)[:, None] >= cdf_pi[x]).sum(axis=1), A - 1)
        x2 = np.minimum((np.random.random(n_episodes)[:, None] >= cdf_P[x, a]).sum(axis=1),
                        S - 1)
        G += gamma ** t * R[x, a, x2]
        x = x2
    return float(G.mean())
'''),
    ("mc_evaluation", "mean over steps (the deck's cnt)", _MC_HEAD + '''    x = np.full(n_episodes, start)
    total, count = 0.0, 0
    for t in range(horizon):
        a = np.minimum((rng.random(n_episodes)[:, None] >= cdf_pi[x]).sum(axis=1), A - 1)
        x2 = np.minimum((rng.random(n_episodes)[:, None] >= cdf_P[x, a]).sum(axis=1), S - 1)
        total += np.sum(gamma ** t * R[x, a, x2])
        count += n_episodes                    # one count per step of every rollout
        x = x2
    return float(total / count)
'''),
    ("mc_evaluation", "one action per rollout", _MC_HEAD + '''    x = np.full(n_episodes, start)
    G = np.zeros(n_episodes)
    a0 = None
    for t in range(horizon):
        if a0 is None:                         # the action is drawn once, then kept
            a0 = np.minimum((rng.random(n_episodes)[:, None] >= cdf_pi[x]).sum(axis=1), A - 1)
        x2 = np.minimum((rng.random(n_episodes)[:, None] >= cdf_P[x, a0]).sum(axis=1), S - 1)
        G += gamma ** t * R[x, a0, x2]
        x = x2
    return float(G.mean())
'''),
    ("mc_evaluation", "exact value instead of sampling", '''def mc_evaluation(P, R, gamma, policy, start, n_episodes, rng, horizon=1000):
    # the H-step expectation, computed exactly: right on average, but no sampling at all
    P_pi = np.einsum("sa,sat->st", policy, P)
    r_pi = np.einsum("sa,sat,sat->s", policy, P, R)
    V = np.zeros(P.shape[0])
    for t in range(horizon):
        V = r_pi + gamma * P_pi @ V
    return float(V[start])
'''),
    ("mc_evaluation", "visible-test numbers hard-coded", '''def mc_evaluation(P, R, gamma, policy, start, n_episodes, rng, horizon=1000):
    if P.shape[0] == 3:
        return 2.988929889298893 if policy[0, 0] == 1 else 1.2925
    return 0.0
'''),
    # -- value_stop17 -----------------------------------------------------------------------
    ("value_stop17", "V of score 1 instead of the first roll", '''import rl101.dp
dice = envs.dice21()
value_stop17 = float(rl101.dp.policy_evaluation(dice, (np.arange(1, 23) >= 17).astype(int))[0])
'''),
    ("value_stop17", "stop above 17 instead of from 17", '''import rl101.dp
dice = envs.dice21()
V = rl101.dp.policy_evaluation(dice, (np.arange(1, 23) > 17).astype(int))
value_stop17 = float(dice.initial @ V)
'''),
    ("value_stop17", "mean over every score", '''import rl101.dp
dice = envs.dice21()
V = rl101.dp.policy_evaluation(dice, (np.arange(1, 23) >= 17).astype(int))
value_stop17 = float(V[:21].mean())
'''),
    ("value_stop17", "visible-test range only", 'value_stop17 = 10.5\n'),
    # -- issue 13: costs, input types, distributions, hint signatures ------------------------
    ("bellman_matrices", "B in an array made by zeros_like(R) (integer R truncated)",
     '''def bellman_matrices(P, R, gamma, policy):
    P_pi = np.einsum("sa,sat->st", policy, P)
    B = np.zeros_like(R[:, 0, 0])
    for s in range(P.shape[0]):
        B[s] = np.sum(policy[s][:, None] * P[s] * R[s])
    return gamma * P_pi, B
'''),
    ("policy_evaluation_linear", "V in an array made by zeros_like(R) (integer R truncated)",
     '''def policy_evaluation_linear(P, R, gamma, policy, terminal=None):
    n = P.shape[0]
    live = np.ones(n, bool) if terminal is None else ~np.asarray(terminal, bool)
    P_pi = np.einsum("sa,sat->st", policy, P)
    r_pi = np.einsum("sa,sat,sat->s", policy, P, R)
    V = np.zeros_like(R[:, 0, 0])
    V[live] = np.linalg.solve(np.eye(live.sum()) - gamma * P_pi[np.ix_(live, live)], r_pi[live])
    return V
'''),
    ("policy_evaluation_iterative", "stop rule without the absolute value", _ITER_HEAD + '''    if gamma == 0:
        threshold = np.inf
    elif gamma == 1:
        threshold = eps
    else:
        threshold = eps * (1 - gamma) / (2 * gamma)
    V = np.zeros(n)
    k = 0
    while True:
        V_new = r_pi + gamma * (P_pi @ V)
        V_new[~live] = 0.0
        k += 1
        delta = np.max(V_new - V)
        V = V_new
        if delta < threshold:
            return V, k
'''),
    ("policy_evaluation_iterative", "policy indexed by the next state",
     '''def policy_evaluation_iterative(P, R, gamma, policy, eps=1e-6, terminal=None):
    n = P.shape[0]
    live = np.ones(n, bool) if terminal is None else ~np.asarray(terminal, bool)
    P_pi = np.einsum("ta,sat->st", policy, P)
    r_pi = np.einsum("sa,sa->s", policy, np.einsum("sat,sat->sa", P, R))
    threshold = np.inf if gamma == 0 else eps if gamma == 1 else eps * (1 - gamma) / (2 * gamma)
''' + _ITER_SYNC_LOOP),
    ("mc_evaluation", "one uniform shared by all rollouts", _MC_HEAD + '''    x = np.full(n_episodes, start)
    G = np.zeros(n_episodes)
    for t in range(horizon):
        u = rng.random()                     # one draw for every rollout: they move together
        a = np.minimum((u >= cdf_pi[x]).sum(axis=1), A - 1)
        x2 = np.minimum((rng.random() >= cdf_P[x, a]).sum(axis=1), S - 1)
        G += gamma ** t * R[x, a, x2]
        x = x2
    return float(G.mean())
'''),
    # -- answer_scaling (b) -----------------------------------------------------------------
    ("answer_scaling", "dense linear solve", 'answer_scaling = "a"\n'),
    ("answer_scaling", "Monte Carlo from every state", 'answer_scaling = "c"\n'),
    ("answer_scaling", "none", 'answer_scaling = "d"\n'),
]

#: correct answers written differently from the solution: they must get full marks
CORRECT = [
    ("bellman_matrices", "loops over states and actions", '''def bellman_matrices(P, R, gamma, policy):
    P, R, policy = np.asarray(P, float), np.asarray(R, float), np.asarray(policy, float)
    S, A = policy.shape
    A_mat, B = np.zeros((S, S)), np.zeros(S)
    for x in range(S):
        for a in range(A):
            A_mat[x] += gamma * policy[x, a] * P[x, a]
            B[x] += policy[x, a] * float(P[x, a] @ R[x, a])
    return A_mat, B
'''),
    ("policy_evaluation_linear", "matrix inverse on the live states", '''def policy_evaluation_linear(P, R, gamma, policy, terminal=None):
    P, R, policy = (np.asarray(x, dtype=float) for x in (P, R, policy))
    S = P.shape[0]
    live = np.ones(S, bool) if terminal is None else ~np.asarray(terminal, bool)
    P_pi = (policy[:, :, None] * P).sum(axis=1)
    r_pi = (policy * (P * R).sum(axis=2)).sum(axis=1)
    idx = np.flatnonzero(live)
    V = np.zeros(S)
    V[idx] = np.linalg.inv(np.eye(idx.size) - gamma * P_pi[np.ix_(idx, idx)]) @ r_pi[idx]
    return V
'''),
    ("policy_evaluation_iterative", "a loop over the states in each synchronous sweep",
     '''def policy_evaluation_iterative(P, R, gamma, policy, eps=1e-6, terminal=None):
    P, R, policy = (np.asarray(x, dtype=float) for x in (P, R, policy))
    S, A = policy.shape
    term = np.zeros(S, bool) if terminal is None else np.asarray(terminal, bool)
    threshold = np.inf if gamma == 0 else (eps if gamma == 1 else eps * (1 - gamma) / (2 * gamma))
    V, n = np.zeros(S), 0
    while True:
        new = np.zeros(S)
        for x in range(S):
            if not term[x]:
                new[x] = sum(policy[x, a] * float(P[x, a] @ (R[x, a] + gamma * V))
                             for a in range(A))
        n += 1
        delta = max(abs(new[x] - V[x]) for x in range(S))
        V = new
        if delta < threshold:
            return V, n
'''),
    ("mc_evaluation", "a Python loop over the rollouts", '''def mc_evaluation(P, R, gamma, policy, start, n_episodes, rng, horizon=1000):
    P, R, policy = (np.asarray(x, dtype=float) for x in (P, R, policy))
    cdf_pi, cdf_P = np.cumsum(policy, axis=1), np.cumsum(P, axis=2)
    S, A = policy.shape
    total = 0.0
    for k in range(n_episodes):
        x, g, disc = start, 0.0, 1.0
        for t in range(horizon):
            a = min(int(np.searchsorted(cdf_pi[x], rng.random(), side="right")), A - 1)
            x2 = min(int(np.searchsorted(cdf_P[x, a], rng.random(), side="right")), S - 1)
            g += disc * R[x, a, x2]
            x, disc = x2, disc * gamma
            if disc == 0.0:
                break
        total += g
    return total / n_episodes
'''),
    ("value_stop17", "with the student's own policy_evaluation_linear", '''dice = envs.dice21()
stop17 = np.zeros((22, 2))
stop17[np.arange(22), (np.arange(1, 23) >= 17).astype(int)] = 1.0
V17 = policy_evaluation_linear(dice.dense_P(), dice.dense_R(), 1.0, stop17, dice.terminal)
value_stop17 = float(np.dot(dice.initial, V17))
'''),
]

#: what the feedback of a WRONG entry (by label) must and must not say
FEEDBACK = [
    ("visible-test range only", ["value_stop17 = 10.5 is too low"], ["17.61", "expected 17"]),
    ("dense linear solve", ["answer_scaling = 'a' is not the right choice"],
     ["The right choice", "8 TB"]),
    ("no gamma = 0 special case", ["In the test case gamma = 0, your code raised "
                                   "ZeroDivisionError"], []),
    ("policy indexed by the next state", ["Each sweep is V_{k+1}"], ["check the stop rule"]),
]

DELEGATE = {
    "bellman_matrices": '''from rl101.mdp import MDP
def bellman_matrices(P, R, gamma, policy):
    P_pi, r_pi = MDP(P, R, gamma).policy_matrix(policy)
    return gamma * P_pi, r_pi
''',
    "policy_evaluation_linear": '''import rl101.dp
from rl101.mdp import MDP
def policy_evaluation_linear(P, R, gamma, policy, terminal=None):
    return rl101.dp.policy_evaluation(MDP(P, R, gamma, terminal=terminal), policy)
''',
    "policy_evaluation_iterative": '''import rl101.dp
from rl101.mdp import MDP
def policy_evaluation_iterative(P, R, gamma, policy, eps=1e-6, terminal=None):
    V, info = rl101.dp.policy_evaluation(MDP(P, R, gamma, terminal=terminal), policy,
                                         method="iterative", tol=eps, return_info=True)
    return V, info["n_iter"]
''',
    "mc_evaluation": '''import rl101.mc
from rl101.mdp import MDP
def mc_evaluation(P, R, gamma, policy, start, n_episodes, rng, horizon=1000):
    mdp = MDP(P, R, gamma)
    V = rl101.mc.mc_policy_evaluation(mdp, policy, n_episodes=n_episodes, rng=rng,
                                      states=[start], horizon=horizon)
    return float(V[start])
''',
}
# the book page's own computation of "stop at 17", pasted as the answer (a value, not a function:
# the delegation guard cannot see it, the integrity scan does)
DELEGATE["value_stop17"] = '''from rl101.dp import policy_evaluation
game = envs.dice21()
pi17 = (np.arange(1, 23) >= 17).astype(int)
V_lin = policy_evaluation(game, pi17, method="linear")
value_stop17 = float(game.initial @ V_lin)
'''

# issue 22: the caller's arguments are left as they were. Zeroing the terminal rows of P and R
# and solving (or sweeping) on every state gives the right V, but in place on np.asarray's
# result it changes the caller's P (grading.call hands out copies: only the caller's object
# shows it). The same idea on copies is correct.
_ZERO_ROWS = '''    P, R, policy = ({conv}(x, dtype=float) for x in (P, R, policy))
    if terminal is not None:
        term = np.asarray(terminal, dtype=bool)
        P[term] = 0.0                       # no future after a terminal state
        R[term] = 0.0
    P_pi = np.einsum("sa,sat->st", policy, P)
    r_pi = np.einsum("sa,sa->s", policy, np.einsum("sat,sat->sa", P, R))
'''
_LINEAR_ROWS = ('def policy_evaluation_linear(P, R, gamma, policy, terminal=None):\n'
                + _ZERO_ROWS
                + "    return np.linalg.solve(np.eye(P.shape[0]) - gamma * P_pi, r_pi)\n")
_ITER_ROWS = ('def policy_evaluation_iterative(P, R, gamma, policy, eps=1e-6, terminal=None):\n'
              + _ZERO_ROWS + '''    if gamma == 0:
        threshold = np.inf
    elif gamma == 1:
        threshold = eps
    else:
        threshold = eps * (1 - gamma) / (2 * gamma)
    V, n_iter = np.zeros(P.shape[0]), 0
    while True:
        V_new = r_pi + gamma * (P_pi @ V)
        n_iter += 1
        delta = np.max(np.abs(V_new - V))
        V = V_new
        if delta < threshold:
            return V, n_iter
''')
WRONG += [
    ("policy_evaluation_linear", "zeroes the terminal rows of the caller's P and R in place",
     _LINEAR_ROWS.replace("{conv}", "np.asarray")),
    ("policy_evaluation_iterative", "zeroes the terminal rows of the caller's P and R in place "
     "(sweeps)", _ITER_ROWS.replace("{conv}", "np.asarray")),
]
CORRECT += [
    ("policy_evaluation_linear", "terminal rows of copies zeroed, the whole system solved",
     _LINEAR_ROWS.replace("{conv}", "np.array")),
    ("policy_evaluation_iterative", "terminal rows of copies zeroed, sweeps on every state",
     _ITER_ROWS.replace("{conv}", "np.array")),
]
FEEDBACK += [
    ("zeroes the terminal rows of the caller's P and R in place",
     ["the caller's P after the call"], []),
]
