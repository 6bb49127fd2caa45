"""Typical wrong answers for chapter 3 (policy iteration, value iteration, LP, the 4x3 grid).

Each WRONG entry is the full source of one solution cell; it must lose the points of that
cell's test (``test_<grade_id>``) and nothing else. Each DELEGATE entry calls rl101's reference
implementation and must score 0 there. Used by tests/test_exercises.py.
"""

ASSIGNMENT = "03-policy-iteration"

#: solution grade_id -> the name that the cell defines
FUNCTIONS = {
    "q_from_v": "q_from_v",
    "greedy_policy": "greedy_policy",
    "policy_iteration": "policy_iteration",
    "value_iteration": "value_iteration",
    "solve_lp_primal": "solve_lp_primal",
    "lp_dual_choice": "answer_dual_xi",
    "route_params": "route_params",
    "pit_params": "pit_params",
    "turnback_params": "turnback_params",
    "mouse_sweeps": "mouse_first_positive_sweep",
}

WRONG = [
    # -- q_from_v -------------------------------------------------------------------------
    ("q_from_v", "gamma missing", '''def q_from_v(P, R, gamma, V):
    r = np.einsum("sat,sat->sa", P, R)
    return r + P @ V
'''),
    ("q_from_v", "reward not weighted by the probabilities", '''def q_from_v(P, R, gamma, V):
    return R.sum(axis=2) + gamma * (P @ V)
'''),
    ("q_from_v", "max over next states instead of the expectation", '''def q_from_v(P, R, gamma, V):
    r = np.einsum("sat,sat->sa", P, R)
    return r + gamma * np.where(P > 0, V, -np.inf).max(axis=2)
'''),
    ("q_from_v", "visible numbers hard-coded", '''def q_from_v(P, R, gamma, V):
    return np.array([[0.738, 0.549, 0.549], [1.161, 0.738, 0.549], [1.549, 1.161, 1.161]])
'''),
    ("q_from_v", "delegates to MDP.backup", '''def q_from_v(P, R, gamma, V):
    return MDP(P, R, gamma).backup(V)
'''),
    # -- greedy_policy --------------------------------------------------------------------
    ("greedy_policy", "argmax of the immediate reward only", '''def greedy_policy(P, R, gamma, V):
    return np.argmax(np.einsum("sat,sat->sa", P, R), axis=1)
'''),
    ("greedy_policy", "ties to the highest index", '''def greedy_policy(P, R, gamma, V):
    Q = np.einsum("sat,sat->sa", P, R) + gamma * (P @ V)
    A = Q.shape[1]
    return A - 1 - np.argmax(Q[:, ::-1], axis=1)
'''),
    ("greedy_policy", "gamma missing", '''def greedy_policy(P, R, gamma, V):
    Q = np.einsum("sat,sat->sa", P, R) + P @ V
    return np.argmax(Q, axis=1)
'''),
    ("greedy_policy", "reward missing", '''def greedy_policy(P, R, gamma, V):
    return np.argmax(gamma * (P @ V), axis=1)
'''),
    ("greedy_policy", "visible answers hard-coded", '''def greedy_policy(P, R, gamma, V):
    if P.shape[0] == 3:
        return np.array([0, 0, 0])
    if gamma == 1.0:
        return np.array([1, 1, 1, 0, 0, 0, 0, 0, 0, 3, 3, 3])
    return np.array([0, 0, 1, 0, 0, 0, 3, 0, 0, 0, 0, 2])
'''),
    # -- policy_iteration -----------------------------------------------------------------
    ("policy_iteration", "stops after one improvement",
     '''def policy_iteration(P, R, gamma, terminal=None):
    S = P.shape[0]
    live = np.ones(S, bool) if terminal is None else ~np.asarray(terminal, bool)
    r = np.einsum("sat,sat->sa", P, R)
    rows = np.arange(S)

    def evaluate(pi):
        V = np.zeros(S)
        M = np.eye(live.sum()) - gamma * P[rows, pi][np.ix_(live, live)]
        V[live] = np.linalg.solve(M, r[rows, pi][live])
        return V

    pi = np.argmax(r, axis=1)
    V = evaluate(pi)
    pi = np.argmax(r + gamma * (P @ V), axis=1)  # one improvement, then stop
    return evaluate(pi), pi
'''),
    ("policy_iteration", "evaluation over all states: singular with gamma = 1",
     '''def policy_iteration(P, R, gamma, terminal=None):
    S = P.shape[0]
    r = np.einsum("sat,sat->sa", P, R)
    rows = np.arange(S)
    pi = np.zeros(S, dtype=int)
    while True:
        V = np.linalg.solve(np.eye(S) - gamma * P[rows, pi], r[rows, pi])
        new_pi = np.argmax(r + gamma * (P @ V), axis=1)
        if np.array_equal(new_pi, pi):
            return V, pi
        pi = new_pi
'''),
    ("policy_iteration", "gamma missing in the evaluation",
     '''def policy_iteration(P, R, gamma, terminal=None):
    S = P.shape[0]
    live = np.ones(S, bool) if terminal is None else ~np.asarray(terminal, bool)
    r = np.einsum("sat,sat->sa", P, R)
    rows = np.arange(S)
    pi = np.zeros(S, dtype=int)
    for _ in range(100):
        V = np.zeros(S)
        M = np.eye(live.sum()) - P[rows, pi][np.ix_(live, live)]
        V[live] = np.linalg.lstsq(M, r[rows, pi][live], rcond=None)[0]
        new_pi = np.argmax(r + gamma * (P @ V), axis=1)
        if np.array_equal(new_pi, pi):
            break
        pi = new_pi
    return V, pi
'''),
    ("policy_iteration", "improvement ignores V (greedy for r only)",
     '''def policy_iteration(P, R, gamma, terminal=None):
    S = P.shape[0]
    live = np.ones(S, bool) if terminal is None else ~np.asarray(terminal, bool)
    r = np.einsum("sat,sat->sa", P, R)
    rows = np.arange(S)
    pi = np.argmax(r, axis=1)
    V = np.zeros(S)
    M = np.eye(live.sum()) - gamma * P[rows, pi][np.ix_(live, live)]
    V[live] = np.linalg.solve(M, r[rows, pi][live])
    return V, pi
'''),
    ("policy_iteration", "visible answers hard-coded",
     '''def policy_iteration(P, R, gamma, terminal=None):
    if P.shape[0] == 3:
        return np.array([0.81, 0.9, 1.0]) / 0.271, np.array([0, 0, 0])
    V = np.array([17.66, 17.668, 17.69, 17.672, 17.645, 17.633, 17.652, 17.713, 17.826, 17.565,
                  17.484, 17.558, 17.764, 18.083, 18.5, 16, 17, 18, 19, 20, 21, 0])
    return V, np.array([0] * 15 + [1] * 6 + [0])
'''),
    # -- value_iteration ------------------------------------------------------------------
    ("value_iteration", "in-place (Gauss-Seidel) sweeps",
     '''def value_iteration(P, R, gamma, eps=1e-6):
    S = P.shape[0]
    r = np.einsum("sat,sat->sa", P, R)
    threshold = np.inf if gamma == 0 else eps if gamma == 1 else eps * (1 - gamma) / (2 * gamma)
    V = np.zeros(S)
    n_iter = 0
    while True:
        n_iter += 1
        delta = 0.0
        for s in range(S):
            v = (r[s] + gamma * (P[s] @ V)).max()
            delta = max(delta, abs(v - V[s]))
            V[s] = v
        if delta < threshold:
            break
    return V, np.argmax(r + gamma * (P @ V), axis=1), n_iter
'''),
    ("value_iteration", "stop rule ||dV|| < eps without the factor",
     '''def value_iteration(P, R, gamma, eps=1e-6):
    r = np.einsum("sat,sat->sa", P, R)
    V = np.zeros(P.shape[0])
    n_iter = 0
    while True:
        V_next = (r + gamma * (P @ V)).max(axis=1)
        n_iter += 1
        delta = np.abs(V_next - V).max()
        V = V_next
        if delta < eps:
            break
    return V, np.argmax(r + gamma * (P @ V), axis=1), n_iter
'''),
    ("value_iteration", "stop rule without the 2", '''def value_iteration(P, R, gamma, eps=1e-6):
    r = np.einsum("sat,sat->sa", P, R)
    threshold = np.inf if gamma == 0 else eps if gamma == 1 else eps * (1 - gamma) / gamma
    V = np.zeros(P.shape[0])
    n_iter = 0
    while True:
        V_next = (r + gamma * (P @ V)).max(axis=1)
        n_iter += 1
        delta = np.abs(V_next - V).max()
        V = V_next
        if delta < threshold:
            break
    return V, np.argmax(r + gamma * (P @ V), axis=1), n_iter
'''),
    ("value_iteration", "n_iter counts from 0", '''def value_iteration(P, R, gamma, eps=1e-6):
    r = np.einsum("sat,sat->sa", P, R)
    threshold = np.inf if gamma == 0 else eps if gamma == 1 else eps * (1 - gamma) / (2 * gamma)
    V = np.zeros(P.shape[0])
    k = 0
    while True:
        V_next = (r + gamma * (P @ V)).max(axis=1)
        delta = np.abs(V_next - V).max()
        V = V_next
        if delta < threshold:
            break
        k += 1
    return V, np.argmax(r + gamma * (P @ V), axis=1), k
'''),
    ("value_iteration", "no special case for gamma = 0 (division by zero)",
     '''def value_iteration(P, R, gamma, eps=1e-6):
    r = np.einsum("sat,sat->sa", P, R)
    threshold = eps if gamma == 1 else eps * (1 - gamma) / (2 * gamma)
    V = np.zeros(P.shape[0])
    n_iter = 0
    while True:
        V_next = (r + gamma * (P @ V)).max(axis=1)
        n_iter += 1
        delta = np.abs(V_next - V).max()
        V = V_next
        if delta < threshold:
            break
    return V, np.argmax(r + gamma * (P @ V), axis=1), n_iter
'''),
    ("value_iteration", "visible answers hard-coded", '''def value_iteration(P, R, gamma, eps=1e-6):
    if P.shape[0] == 3:
        return np.array([0.81, 0.9, 1.0]) / 0.271, np.array([0, 0, 0]), 160
    V = np.array([0.812, 0.868, 0.918, 0, 0.762, 0, 0.660, 0, 0.705, 0.655, 0.611, 0.388])
    return V, np.array([1, 1, 1, 0, 0, 0, 0, 0, 0, 3, 3, 3]), 28
'''),
    # -- solve_lp_primal ------------------------------------------------------------------
    ("solve_lp_primal", "maximises the objective", '''def solve_lp_primal(P, R, gamma):
    import pulp

    S, A, _ = P.shape
    r = np.einsum("sat,sat->sa", P, R)
    problem = pulp.LpProblem("mdp", pulp.LpMaximize)
    V = [pulp.LpVariable(f"V_{x}") for x in range(S)]
    problem += pulp.lpSum(V)
    for x in range(S):
        for a in range(A):
            problem += V[x] - gamma * pulp.lpDot(P[x, a].tolist(), V) >= float(r[x, a])
    problem.solve(pulp.PULP_CBC_CMD(msg=False))
    return np.array([v.value() for v in V], dtype=float)
'''),
    ("solve_lp_primal", "constraints flipped (<=)", '''def solve_lp_primal(P, R, gamma):
    import pulp

    S, A, _ = P.shape
    r = np.einsum("sat,sat->sa", P, R)
    problem = pulp.LpProblem("mdp", pulp.LpMinimize)
    V = [pulp.LpVariable(f"V_{x}") for x in range(S)]
    problem += pulp.lpSum(V)
    for x in range(S):
        for a in range(A):
            problem += V[x] - gamma * pulp.lpDot(P[x, a].tolist(), V) <= float(r[x, a])
    problem.solve(pulp.PULP_CBC_CMD(msg=False))
    return np.array([v.value() for v in V], dtype=float)
'''),
    ("solve_lp_primal", "objective and constraints both flipped (worst policy)",
     '''def solve_lp_primal(P, R, gamma):
    import pulp

    S, A, _ = P.shape
    r = np.einsum("sat,sat->sa", P, R)
    problem = pulp.LpProblem("mdp", pulp.LpMaximize)
    V = [pulp.LpVariable(f"V_{x}") for x in range(S)]
    problem += pulp.lpSum(V)
    for x in range(S):
        for a in range(A):
            problem += V[x] - gamma * pulp.lpDot(P[x, a].tolist(), V) <= float(r[x, a])
    problem.solve(pulp.PULP_CBC_CMD(msg=False))
    return np.array([v.value() for v in V], dtype=float)
'''),
    ("solve_lp_primal", "reward not weighted by the probabilities",
     '''def solve_lp_primal(P, R, gamma):
    import pulp

    S, A, _ = P.shape
    r = R.sum(axis=2)
    problem = pulp.LpProblem("mdp", pulp.LpMinimize)
    V = [pulp.LpVariable(f"V_{x}") for x in range(S)]
    problem += pulp.lpSum(V)
    for x in range(S):
        for a in range(A):
            problem += V[x] - gamma * pulp.lpDot(P[x, a].tolist(), V) >= float(r[x, a])
    problem.solve(pulp.PULP_CBC_CMD(msg=False))
    return np.array([v.value() for v in V], dtype=float)
'''),
    ("solve_lp_primal", "visible numbers hard-coded", '''def solve_lp_primal(P, R, gamma):
    return np.array([0.81, 0.9, 1.0]) / 0.271
'''),
    # -- issue 13: costs, input types -----------------------------------------------------
    ("q_from_v", "Q in an array made by zeros_like(R) (integer R truncated)", '''def q_from_v(P, R, gamma, V):
    Q = np.zeros_like(R[:, :, 0])
    for s in range(P.shape[0]):
        Q[s] = (P[s] * (R[s] + gamma * V)).sum(axis=1)
    return Q
'''),
    ("value_iteration", "stop rule without the absolute value", '''def value_iteration(P, R, gamma, eps=1e-6):
    r = np.einsum("sat,sat->sa", P, R)
    threshold = np.inf if gamma == 0 else eps if gamma == 1 else eps * (1 - gamma) / (2 * gamma)
    V = np.zeros(P.shape[0])
    n_iter = 0
    while True:
        V_next = (r + gamma * (P @ V)).max(axis=1)
        n_iter += 1
        delta = np.max(V_next - V)
        V = V_next
        if delta < threshold:
            break
    return V, np.argmax(r + gamma * (P @ V), axis=1), n_iter
'''),
    ("solve_lp_primal", "variables bounded below by 0", '''def solve_lp_primal(P, R, gamma):
    import pulp

    S, A, _ = P.shape
    r = np.einsum("sat,sat->sa", P, R)
    problem = pulp.LpProblem("mdp", pulp.LpMinimize)
    V = [pulp.LpVariable(f"V_{x}", lowBound=0) for x in range(S)]
    problem += pulp.lpSum(V)
    for x in range(S):
        for a in range(A):
            problem += V[x] - gamma * pulp.lpDot(P[x, a].tolist(), V) >= float(r[x, a])
    problem.solve(pulp.PULP_CBC_CMD(msg=False))
    return np.array([v.value() for v in V], dtype=float)
'''),
    # -- lp_dual_choice -------------------------------------------------------------------
    ("lp_dual_choice", "a: positive reward", 'answer_dual_xi = "a"\n'),
    ("lp_dual_choice", "c: slack constraint", 'answer_dual_xi = "c"\n'),
    ("lp_dual_choice", "d: reached surely", 'answer_dual_xi = "d"\n'),
    # -- route_params ---------------------------------------------------------------------
    ("route_params", "Russell & Norvig's setting (the long way)",
     'route_params = dict(gamma=1.0, noise=0.2, living_reward=-0.04)\n'),
    ("route_params", "life is bad, -0.2 (North from the start)",
     'route_params = dict(gamma=1.0, noise=0.2, living_reward=-0.2)\n'),
    ("route_params", "noise 0: tie at the start",
     'route_params = dict(gamma=1.0, noise=0.0, living_reward=-1.0)\n'),
    ("route_params", "life is horrible: into the pit",
     'route_params = dict(gamma=1.0, noise=0.2, living_reward=-1.7)\n'),
    ("route_params", "claims impossible", 'route_params = None\n'),
    ("route_params", "noise out of range",
     'route_params = dict(gamma=1.0, noise=0.8, living_reward=-1.0)\n'),
    # -- pit_params -----------------------------------------------------------------------
    ("pit_params", "the short-route regime",
     'pit_params = dict(gamma=1.0, noise=0.2, living_reward=-1.0)\n'),
    ("pit_params", "claims impossible", 'pit_params = None\n'),
    ("pit_params", "-1.7 with heavy discounting",
     'pit_params = dict(gamma=0.5, noise=0.2, living_reward=-1.7)\n'),
    ("pit_params", "gamma = 1 with a positive living reward (diverges)",
     'pit_params = dict(gamma=1.0, noise=0.2, living_reward=1.0)\n'),
    ("pit_params", "missing key", 'pit_params = dict(gamma=1.0, living_reward=-2.0)\n'),
    # -- turnback_params ----------------------------------------------------------------
    ("turnback_params", "positive living reward (not allowed)",
     'turnback_params = dict(gamma=0.9, noise=0.2, living_reward=1.0)\n'),
    ("turnback_params", "high noise, tiny cost",
     'turnback_params = dict(gamma=1.0, noise=0.5, living_reward=-0.01)\n'),
    ("turnback_params", "no noise, almost free living",
     'turnback_params = dict(gamma=0.99, noise=0.0, living_reward=-0.001)\n'),
    # -- mouse_sweeps ---------------------------------------------------------------------
    ("mouse_sweeps", "counts the -1 moves only", 'mouse_first_positive_sweep = 5\n'),
    ("mouse_sweeps", "the sweep at which value iteration stops",
     'mouse_first_positive_sweep = 9\n'),
    ("mouse_sweeps", "the deck's third iteration", 'mouse_first_positive_sweep = 3\n'),
    ("mouse_sweeps", "a float, not an int", 'mouse_first_positive_sweep = 6.0\n'),
]

#: correct answers written differently from the solution: they must get full marks
CORRECT = [
    ("q_from_v", "loops over states and actions", '''def q_from_v(P, R, gamma, V):
    P, R, V = np.asarray(P, float), np.asarray(R, float), np.asarray(V, float)
    S, A, _ = P.shape
    Q = np.empty((S, A))
    for x in range(S):
        for a in range(A):
            Q[x, a] = sum(P[x, a, y] * (R[x, a, y] + gamma * V[y]) for y in range(S))
    return Q
'''),
    ("greedy_policy", "loops, the first maximum kept by a strict comparison", '''def greedy_policy(P, R, gamma, V):
    P, R, V = np.asarray(P, float), np.asarray(R, float), np.asarray(V, float)
    S, A, _ = P.shape
    pi = np.zeros(S, dtype=int)
    for x in range(S):
        best = -np.inf
        for a in range(A):
            q = float(P[x, a] @ R[x, a]) + gamma * float(P[x, a] @ V)
            if q > best:
                best, pi[x] = q, a
    return pi
'''),
    ("policy_iteration", "from the all-zeros policy, np.isclose to keep tied actions", '''def policy_iteration(P, R, gamma, terminal=None):
    P, R = np.asarray(P, float), np.asarray(R, float)
    S, A, _ = P.shape
    live = np.ones(S, bool) if terminal is None else ~np.asarray(terminal, bool)
    r = (P * R).sum(axis=2)
    pi = np.zeros(S, dtype=int)
    while True:
        V = np.zeros(S)
        M = np.eye(S) - gamma * P[np.arange(S), pi]
        V[live] = np.linalg.solve(M[np.ix_(live, live)], r[np.arange(S), pi][live])
        Q = r + gamma * np.einsum("sat,t->sa", P, V)
        keep = np.isclose(Q[np.arange(S), pi], Q.max(axis=1), rtol=1e-12, atol=1e-12)
        new = np.where(keep, pi, Q.argmax(axis=1))
        if (new == pi).all():
            return V, pi
        pi = new
'''),
    ("value_iteration", "a loop over the actions in each synchronous sweep", '''def value_iteration(P, R, gamma, eps=1e-6):
    P, R = np.asarray(P, float), np.asarray(R, float)
    S, A, _ = P.shape
    if gamma == 0:
        threshold = float("inf")
    else:
        threshold = eps if gamma == 1 else eps * (1 - gamma) / (2 * gamma)
    V, n = np.zeros(S), 0
    while True:
        Q = np.stack([(P[:, a] * (R[:, a] + gamma * V)).sum(axis=1) for a in range(A)], axis=1)
        new = Q.max(axis=1)
        n += 1
        done = np.linalg.norm(new - V, ord=np.inf) < threshold
        V = new
        if done:
            Q = np.stack([(P[:, a] * (R[:, a] + gamma * V)).sum(axis=1) for a in range(A)],
                         axis=1)
            return V, Q.argmax(axis=1), n
'''),
    ("solve_lp_primal", "explicit free bounds, constraints as sums", '''def solve_lp_primal(P, R, gamma):
    import pulp

    P, R = np.asarray(P, float), np.asarray(R, float)
    S, A, _ = P.shape
    prob = pulp.LpProblem("primal", pulp.LpMinimize)
    V = [pulp.LpVariable(f"v{x}", lowBound=None, upBound=None) for x in range(S)]
    prob += pulp.lpSum(V)
    for x in range(S):
        for a in range(A):
            rhs = float((P[x, a] * R[x, a]).sum())
            prob += V[x] - pulp.lpSum(float(gamma * P[x, a, y]) * V[y] for y in range(S)) >= rhs
    prob.solve(pulp.PULP_CBC_CMD(msg=False))
    return np.array([pulp.value(v) for v in V])
'''),
]

#: what the feedback of a WRONG entry (by label) must and must not say
FEEDBACK = [
    ("a: positive reward", ["answer_dual_xi = 'a' is not the right choice"],
     ["The right choice", "TIGHT primal constraint"]),
    ("claims impossible", [], ["parameters that produce this route exist"]),
    ("high noise, tiny cost", ["turnback_params"], ["No parameters in the ranges make West"]),
    ("no special case for gamma = 0 (division by zero)",
     ["your code raised ZeroDivisionError"], []),
    ("counts the -1 moves only", ["mouse_first_positive_sweep = 5", "moves that cost -1"],
     ["The right number is"]),
    ("the sweep at which value iteration stops", ["value iteration stops"], []),
]

DELEGATE = {
    "q_from_v": '''import rl101.dp
from rl101.mdp import MDP
def q_from_v(P, R, gamma, V):
    return rl101.dp.q_from_v(MDP(P, R, gamma), V)
''',
    "greedy_policy": '''import rl101.dp
from rl101.mdp import MDP
def greedy_policy(P, R, gamma, V):
    return rl101.dp.greedy_policy(MDP(P, R, gamma), V)
''',
    "policy_iteration": '''from rl101.dp import policy_iteration as _reference
from rl101.mdp import MDP
def policy_iteration(P, R, gamma, terminal=None):
    solution = _reference(MDP(P, R, gamma, terminal=terminal))
    return solution.V, solution.pi
''',
    "value_iteration": '''import rl101.dp
from rl101.mdp import MDP
def value_iteration(P, R, gamma, eps=1e-6):
    solution = rl101.dp.value_iteration(MDP(P, R, gamma), tol=eps)
    return solution.V, solution.pi, solution.info["n_iter"]
''',
    "solve_lp_primal": '''import rl101.lp
from rl101.mdp import MDP
def solve_lp_primal(P, R, gamma):
    return rl101.lp.solve_lp(MDP(P, R, gamma)).V
''',
}

# issue 22: the caller's V is left as it was (np.asarray(V, dtype=float) does not copy a float
# array; grading.call hands out copies, so only the caller's object shows it)
WRONG.append(("q_from_v", "scales the caller's V by gamma in place", '''\
def q_from_v(P, R, gamma, V):
    P, V = np.asarray(P, dtype=float), np.asarray(V, dtype=float)
    V *= gamma
    return np.einsum("sat,sat->sa", P, np.asarray(R, dtype=float)) + P @ V
'''))
CORRECT.append(("q_from_v", "a copy of V scaled in place, then a tensordot",
                '''def q_from_v(P, R, gamma, V):
    discounted = np.array(V, dtype=float)
    discounted *= gamma
    P = np.asarray(P, dtype=float)
    return (P * np.asarray(R, dtype=float)).sum(axis=2) + np.tensordot(P, discounted, axes=1)
'''))
FEEDBACK.append(("scales the caller's V by gamma in place", ["the caller's V after q_from_v"],
                 []))
