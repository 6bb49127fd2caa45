"""Typical wrong answers to the chapter 6 exercises (course/source/06-eligibility-traces).

Each ``WRONG`` entry replaces one solution cell; it must lose the points of that exercise's test
cell (and only those). Each ``DELEGATE`` entry calls rl101's reference instead of computing the
answer; it must score 0 on its test cell.
"""

ASSIGNMENT = "06-eligibility-traces"

#: solution grade_id -> the function or variable that the cell defines
FUNCTIONS = {
    "lambda_return": "lambda_return",
    "trace_update": "trace_update",
    "watkins_step": "watkins_step",
    "q_lambda": "q_lambda",
    "answer_cut": "answer_cut",
}

# the backward recursion G_t = step(t, G_{t+1}), from G_T = last
_LRET_HEAD = '''def lambda_return(rewards, values, gamma, lam):
    r = np.asarray(rewards, dtype=float)
    V = np.asarray(values, dtype=float)
    T = len(r)
    G = np.zeros(T)
'''

_LRET_LOOP = '''    for t in range(T - 1, -1, -1):
        g = {step}
        G[t] = g
    return G
'''


def _lret(step: str, last: str = "V[T]") -> str:
    return _LRET_HEAD + f"    g = {last}\n" + _LRET_LOOP.format(step=step)


# Watkins's step with switches for the mistakes
def _watkins(*, greedy="Q[s2, a2] == Q[s2].max()", target="Q[s2].max()",
             done_delta="r - Q[s, a]", after="e *= gamma * lam if greedy else 0.0",
             mark_then_update="e[s, a] += 1.0\n    Q += alpha * delta * e") -> str:
    return f'''def watkins_step(Q, e, s, a, r, s2, a2, done, alpha, gamma, lam):
    Q = np.array(Q, dtype=float)
    e = np.array(e, dtype=float)
    greedy = bool({greedy})
    if done:
        delta = {done_delta}
        greedy = True
    else:
        delta = r + gamma * {target} - Q[s, a]
    {mark_then_update}
    {after}
    return Q, e
'''


# the whole learner with switches for the mistakes
def _q_lambda(*, reset_traces=True, mark="e[s, a] += 1.0", decay="gamma * lam",
              cut="greedy", count="n", choose=None) -> str:
    choose = choose or '''    def choose(x):
        if rng.random() < epsilon:
            return int(rng.integers(n_actions))
        return int(rng.choice(np.flatnonzero(Q[x] == Q[x].max())))
'''
    traces_outside = "" if reset_traces else "    e = np.zeros((n_states, n_actions))\n"
    traces_inside = ("        e = np.zeros((n_states, n_actions))\n" if reset_traces else "")
    return f'''def q_lambda(env, n_episodes, gamma, lam, alpha, epsilon, rng):
    n_states, n_actions = env.observation_space.n, env.action_space.n
    Q = np.zeros((n_states, n_actions))
    steps = np.zeros(n_episodes, dtype=int)
{choose}{traces_outside}    for episode in range(n_episodes):
{traces_inside}        s, _ = env.reset(seed=int(rng.integers(2**31)))
        a = choose(s)
        n = 0
        while True:
            s2, r, terminated, truncated, _ = env.step(a)
            n += 1
            if terminated:
                a2, greedy, delta = 0, True, r - Q[s, a]
            else:
                a2 = choose(s2)
                best = Q[s2].max()
                greedy = Q[s2, a2] == best
                delta = r + gamma * best - Q[s, a]
            {mark}
            Q += alpha * delta * e
            if {cut}:
                e *= {decay}
            else:
                e[:] = 0.0
            if terminated or truncated:
                break
            s, a = s2, a2
        steps[episode] = {count}
    return Q, steps
'''


# the greedy actions of a shortest path in the test maze (what a hard-coding answer memorises)
_MAZE_PI = [1, 1, 1, 1, 1, 1, 0, 0, 0, 0, 0, 0, 0, 0, 0, 1, 1, 1, 1, 0, 0, 0, 0, 0, 0, 0, 0, 3]

WRONG = [
    # -- lambda_return ----------------------------------------------------------------------
    ("lambda_return", "(1 - lambda) weight missing (n-step mixture)", '''def lambda_return(rewards, values, gamma, lam):
    r = np.asarray(rewards, dtype=float)
    V = np.asarray(values, dtype=float)
    T = len(r)
    G = np.zeros(T)
    for t in range(T):
        ret, total = 0.0, 0.0
        for n in range(1, T - t + 1):
            ret += gamma ** (n - 1) * r[t + n - 1]
            G_n = ret + gamma ** n * V[t + n]             # the n-step return
            total += lam ** (n - 1) * G_n                  # no (1 - lam) in front
        G[t] = total
    return G
'''),
    ("lambda_return", "V(x_t) instead of V(x_{t+1})",
     _lret("r[t] + gamma * ((1 - lam) * V[t] + lam * g)")),
    ("lambda_return", "off-by-one discount: r_t discounted too",
     _lret("gamma * (r[t] + (1 - lam) * V[t + 1] + lam * g)")),
    ("lambda_return", "gamma missing on lambda G_{t+1}",
     _lret("r[t] + gamma * (1 - lam) * V[t + 1] + lam * g")),
    ("lambda_return", "last value taken as 0 (time-limit cuts ignored)",
     _lret("r[t] + gamma * ((1 - lam) * V[t + 1] + lam * g)", last="0.0")),
    ("lambda_return", "visible-test numbers hard-coded", '''def lambda_return(rewards, values, gamma, lam):
    if len(rewards) == 3 and gamma == 0.9:
        return {0.5: np.array([0.5445, 0.81, 1.0]), 0.0: np.array([0.36, 0.72, 1.0]),
                1.0: np.array([0.81, 0.9, 1.0])}.get(lam, np.zeros(3))
    return np.zeros(len(rewards))
'''),
    # -- trace_update -----------------------------------------------------------------------
    ("trace_update", "traces never decay", '''def trace_update(e, s, a, gamma, lam, kind="accumulating"):
    e = np.array(e, dtype=float)
    if kind == "accumulating":
        e[s, a] += 1.0
    else:
        e[s, a] = 1.0
    return e
'''),
    ("trace_update", "decay by lambda only (the deck's prose)", '''def trace_update(e, s, a, gamma, lam, kind="accumulating"):
    e = np.array(e, dtype=float) * lam
    if kind == "accumulating":
        e[s, a] += 1.0
    else:
        e[s, a] = 1.0
    return e
'''),
    ("trace_update", "decay by gamma only", '''def trace_update(e, s, a, gamma, lam, kind="accumulating"):
    e = np.array(e, dtype=float) * gamma
    if kind == "accumulating":
        e[s, a] += 1.0
    else:
        e[s, a] = 1.0
    return e
'''),
    ("trace_update", "replacing and accumulating swapped", '''def trace_update(e, s, a, gamma, lam, kind="accumulating"):
    e = np.array(e, dtype=float) * (gamma * lam)
    if kind == "replacing":
        e[s, a] += 1.0
    else:
        e[s, a] = 1.0
    return e
'''),
    ("trace_update", "replacing clears the other actions of the state", '''def trace_update(e, s, a, gamma, lam, kind="accumulating"):
    e = np.array(e, dtype=float) * (gamma * lam)
    if kind == "accumulating":
        e[s, a] += 1.0
    else:
        e[s, :] = 0.0                                   # Sutton & Barto 1st ed.'s variant
        e[s, a] = 1.0
    return e
'''),
    ("trace_update", "mark, then decay", '''def trace_update(e, s, a, gamma, lam, kind="accumulating"):
    e = np.array(e, dtype=float)
    if kind == "accumulating":
        e[s, a] += 1.0
    else:
        e[s, a] = 1.0
    return e * (gamma * lam)
'''),
    ("trace_update", "visible-test numbers hard-coded", '''_HAND = {(0.0, 0, 1): [[0, 1], [0, 0], [0, 0]], (1.0, 0, 1): [[0, 1.45], [0, 0], [0, 0]],
         (1.45, 2, 0): [[0, 0.6525], [0, 0], [1, 0]],
         (1.6525, 0, 1): [[0, 1], [0, 0], [0.45, 0]]}

def trace_update(e, s, a, gamma, lam, kind="accumulating"):
    key = (round(float(np.sum(e)), 4), s, a)
    if np.shape(e) == (3, 2) and key in _HAND:
        return np.array(_HAND[key], dtype=float)
    return np.array(e, dtype=float)
'''),
    # -- watkins_step -----------------------------------------------------------------------
    ("watkins_step", "no cut after an exploratory action (naive Q(lambda))",
     _watkins(after="e *= gamma * lam")),
    ("watkins_step", "traces cut after every action",
     _watkins(after="e[:] = 0.0")),
    ("watkins_step", "ties not counted as greedy",
     _watkins(greedy="a2 == int(np.argmax(Q[s2]))")),
    ("watkins_step", "SARSA target Q(s2, a2) instead of the max",
     _watkins(target="Q[s2, a2]")),
    ("watkins_step", "traces decayed before the update",
     _watkins(mark_then_update="e[s, a] += 1.0\n    e *= gamma * lam\n"
                               "    Q += alpha * delta * e",
              after="e = e if greedy else 0.0 * e")),
    ("watkins_step", "bootstrap from a terminal state",
     _watkins(done_delta="r + gamma * Q[s2].max() - Q[s, a]")),
    ("watkins_step", "visible-test numbers hard-coded", '''def watkins_step(Q, e, s, a, r, s2, a2, done, alpha, gamma, lam):
    Q = np.array(Q, dtype=float)
    if Q.shape == (2, 2) and s == 0 and a == 1:
        return np.array([[0.0, 0.45], [1.0, 0.5]]), np.array([[0.0, 0.72], [0.0, 0.0]])
    if Q.shape == (2, 2) and s == 1:
        return np.array([[0.0, 0.5958], [1.2025, 0.5]]), np.zeros((2, 2))
    if Q.shape == (2, 2):
        return Q, np.array([[0.72, 0.0], [0.0, 0.0]])
    return Q, np.zeros_like(Q)
'''),
    # -- q_lambda ---------------------------------------------------------------------------
    ("q_lambda", "traces not reset between episodes", _q_lambda(reset_traces=False)),
    ("q_lambda", "lambda ignored: one-step Q-learning", _q_lambda(cut="False")),
    ("q_lambda", "decay by lambda only", _q_lambda(decay="lam")),
    ("q_lambda", "traces never decay", _q_lambda(decay="1.0")),
    ("q_lambda", "replacing traces", _q_lambda(mark="e[s, a] = 1.0")),
    ("q_lambda", "steps counted one too many", _q_lambda(count="n + 1")),
    ("q_lambda", "global np.random instead of rng", _q_lambda(choose='''    def choose(x):
        if np.random.random() < epsilon:
            return int(np.random.randint(n_actions))
        return int(np.random.choice(np.flatnonzero(Q[x] == Q[x].max())))
''')),
    ("q_lambda", "visible-test numbers hard-coded", f'''_MAZE_PI = {_MAZE_PI}

def q_lambda(env, n_episodes, gamma, lam, alpha, epsilon, rng):
    n_states, n_actions = env.observation_space.n, env.action_space.n
    Q = np.zeros((n_states, n_actions))
    if (n_states, n_actions) == (28, 4):
        for s, a in enumerate(_MAZE_PI):             # a memorised shortest path
            Q[s, a] = 1.0
    return Q, np.full(n_episodes, 9 + int(rng.integers(3)))
'''),
    # -- answer_cut -------------------------------------------------------------------------
    # -- issue 13: input types, edge values, time limits that bind -------------------------
    ("lambda_return", "returns in an array made by zeros_like(rewards)", '''def lambda_return(rewards, values, gamma, lam):
    rewards = np.asarray(rewards)
    values = np.asarray(values, dtype=float)
    T = len(rewards)
    G = np.zeros_like(rewards)
    g = values[T]
    for t in range(T - 1, -1, -1):
        g = rewards[t] + gamma * ((1 - lam) * values[t + 1] + lam * g)
        G[t] = g
    return G
'''),
    ("trace_update", "replacing written as max(decayed trace, 1)", '''def trace_update(e, s, a, gamma, lam, kind="accumulating"):
    e = np.array(e, dtype=float) * gamma * lam
    if kind == "accumulating":
        e[s, a] += 1.0
    else:
        e[s, a] = max(e[s, a], 1.0)
    return e
'''),
    ("watkins_step", "copies keep an integer table's dtype", '''def watkins_step(Q, e, s, a, r, s2, a2, done, alpha, gamma, lam):
    Q = np.array(Q)
    e = np.array(e, dtype=float)
    if done:
        delta, greedy = r - Q[s, a], True
    else:
        greedy = Q[s2, a2] == Q[s2].max()
        delta = r + gamma * Q[s2].max() - Q[s, a]
    e[s, a] += 1.0
    Q += (alpha * delta * e).astype(Q.dtype)
    e = e * gamma * lam if greedy else np.zeros_like(e)
    return Q, e
'''),
    ("q_lambda", "truncation treated as termination (no bootstrap at the time limit)",
     _q_lambda().replace("            if terminated:\n                a2, greedy",
                         "            if terminated or truncated:\n                a2, greedy")),
    ("answer_cut", "computation", 'answer_cut = "a"\n'),
    ("answer_cut", "learns the behaviour policy", 'answer_cut = "c"\n'),
    ("answer_cut", "traces would diverge", 'answer_cut = "d"\n'),
]

#: correct answers written differently from the solution: they must get full marks
# -- issue 22: flags the statement allows, the caller's arrays left alone ---------------------
WRONG += [
    ("trace_update", "decays the caller's traces in place (np.asarray does not copy)",
     '''def trace_update(e, s, a, gamma, lam, kind="accumulating"):
    e = np.asarray(e, dtype=float)
    e *= gamma * lam
    if kind == "accumulating":
        e[s, a] += 1.0
    else:
        e[s, a] = 1.0
    return e
'''),
    ("watkins_step", "updates the caller's Q and e in place (np.asarray does not copy)",
     _watkins().replace("np.array(Q, dtype=float)", "np.asarray(Q, dtype=float)")
     .replace("np.array(e, dtype=float)", "np.asarray(e, dtype=float)")),
    ("watkins_step", "done tested with `is True` (np.bool_ and 1 bootstrap)",
     _watkins().replace("    if done:\n", "    if done is True:\n")),
]

CORRECT = [
    ("lambda_return", "the forward view: the weighted n-step returns", '''def lambda_return(rewards, values, gamma, lam):
    r = np.asarray(rewards, dtype=float)
    v = np.asarray(values, dtype=float)
    T = r.size
    out = np.zeros(T)
    for t in range(T):
        total, weight_left = 0.0, 1.0
        for n in range(1, T - t + 1):
            G_n = sum(gamma ** k * r[t + k] for k in range(n)) + gamma ** n * v[t + n]
            w = weight_left if n == T - t else (1 - lam) * lam ** (n - 1)
            total += w * G_n
            weight_left -= (1 - lam) * lam ** (n - 1)
        out[t] = total
    return out
'''),
    ("trace_update", "np.where for the mark", '''def trace_update(e, s, a, gamma, lam, kind="accumulating"):
    e = gamma * lam * np.asarray(e, dtype=float)
    hit = np.zeros(e.shape, bool)
    hit[s, a] = True
    if kind == "accumulating":
        return e + hit
    if kind == "replacing":
        return np.where(hit, 1.0, e)
    raise ValueError(kind)
'''),
    ("q_lambda", "with the student's own watkins_step", '''def q_lambda(env, n_episodes, gamma, lam, alpha, epsilon, rng):
    nS, nA = env.observation_space.n, env.action_space.n
    Q = np.zeros((nS, nA))
    lengths = []

    def choose(x):
        if rng.random() < epsilon:
            return int(rng.integers(nA))
        return int(rng.choice(np.flatnonzero(Q[x] == Q[x].max())))

    for episode in range(n_episodes):
        e = np.zeros((nS, nA))
        s, _ = env.reset(seed=int(rng.integers(2**31)))
        a, n = choose(s), 0
        while True:
            s2, r, terminated, truncated, _ = env.step(a)
            n += 1
            a2 = 0 if terminated else choose(s2)
            Q, e = watkins_step(Q, e, s, a, r, s2, a2, terminated, alpha, gamma, lam)
            if terminated or truncated:
                break
            s, a = s2, a2
        lengths.append(n)
    return Q, np.array(lengths, dtype=int)
'''),
]

#: what the feedback of a WRONG entry (by label) must and must not say
CORRECT += [
    ("trace_update", "a dict of kinds, a new array by multiplication", '''\
def trace_update(e, s, a, gamma, lam, kind="accumulating"):
    new = gamma * lam * np.asarray(e, dtype=float)      # a new array: e is not touched
    mark = {"accumulating": new[s, a] + 1.0, "replacing": 1.0}
    if kind not in mark:
        raise ValueError(f"unknown kind {kind!r}")
    new[s, a] = mark[kind]
    return new
'''),
    ("watkins_step", "the flag through bool(), traces rebuilt by np.where", '''\
def watkins_step(Q, e, s, a, r, s2, a2, done, alpha, gamma, lam):
    Q = np.asarray(Q, dtype=float).copy()
    e = np.asarray(e, dtype=float).copy()
    terminal = bool(done)
    boot = 0.0 if terminal else gamma * np.max(Q[s2])
    greedy = terminal or np.isclose(Q[s2, a2], np.max(Q[s2]), rtol=0.0, atol=0.0)
    delta = r + boot - Q[s, a]
    e[s, a] = e[s, a] + 1.0
    Q = Q + alpha * delta * e
    e = np.where(greedy, gamma * lam * e, 0.0)
    return Q, e
'''),
]

FEEDBACK = [
    ("decays the caller's traces in place (np.asarray does not copy)",
     ["the caller's e after the call", "np.asarray(e, dtype=float) does not"], []),
    ("updates the caller's Q and e in place (np.asarray does not copy)",
     ["the caller's Q after the call"], []),
    ("done tested with `is True` (np.bool_ and 1 bootstrap)",
     ["test it with `if done:`, not `done is True`"], []),
    ("replacing written as max(decayed trace, 1)", ["not max(., 1)"], []),
    ("computation", ["answer_cut = 'a' is not the right choice"], ["The right choice"]),
]

DELEGATE = {
    "lambda_return": '''import rl101.mc
def lambda_return(rewards, values, gamma, lam):
    # G_t = r'_t + gamma lam G_{t+1} with r'_t = r_t + gamma (1 - lam) V(x_{t+1}), G_T = V(x_T)
    r = np.asarray(rewards, dtype=float)
    V = np.asarray(values, dtype=float)
    T = len(r)
    shaped = r + gamma * (1 - lam) * V[1:]
    return (rl101.mc.discounted_returns(shaped, gamma * lam)
            + (gamma * lam) ** np.arange(T, 0, -1) * V[T])
''',
    "trace_update": '''import rl101.traces
def trace_update(e, s, a, gamma, lam, kind="accumulating"):
    return rl101.traces.trace_update(e, s, a, gamma=gamma, lam=lam, kind=kind)
''',
    "watkins_step": '''import rl101.control, rl101.traces
def watkins_step(Q, e, s, a, r, s2, a2, done, alpha, gamma, lam):
    Q = np.array(Q, dtype=float)
    greedy = done or Q[s2, a2] == Q[s2].max()
    delta = rl101.control.q_update(Q, s, a, r, s2, done, alpha=1.0, gamma=gamma)[s, a] - Q[s, a]
    marked = rl101.traces.trace_update(e, s, a, gamma=1.0, lam=1.0)
    return Q + alpha * delta * marked, (gamma * lam * marked if greedy else 0.0 * marked)
''',
    "q_lambda": '''import rl101.traces
def q_lambda(env, n_episodes, gamma, lam, alpha, epsilon, rng):
    learned = rl101.traces.q_lambda(env, n_episodes=n_episodes, gamma=gamma, lam=lam,
                                    alpha=alpha, epsilon=epsilon, rng=rng)
    return learned.Q, learned.history["length"]
''',
}
