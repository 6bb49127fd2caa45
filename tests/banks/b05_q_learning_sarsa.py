"""Typical wrong answers to the chapter 5 exercises (course/source/05-q-learning-sarsa).

Each ``WRONG`` entry replaces one solution cell; it must lose the points of that exercise's test
cell (and only those). Each ``DELEGATE`` entry calls rl101's reference instead of computing the
answer; it must score 0 on its test cell.
"""

ASSIGNMENT = "05-q-learning-sarsa"

#: solution grade_id -> the function or variable that the cell defines
FUNCTIONS = {
    "epsilon_greedy": "epsilon_greedy",
    "q_update": "q_update",
    "q_learning": "q_learning",
    "sarsa": "sarsa",
    "answer_on_policy": "answer_on_policy",
    "double_q_update": "double_q_update",
}


def _double_q(target: str = "r + gamma * critic[s2, int(np.argmax(learner[s2]))]",
              tables: str = "(Q1, Q2) if update_first else (Q2, Q1)",
              step: str = "learner[s, a] += alpha * (target - learner[s, a])") -> str:
    return f'''def double_q_update(Q1, Q2, s, a, r, s2, done, alpha, gamma, update_first):
    Q1 = np.array(Q1, dtype=float)
    Q2 = np.array(Q2, dtype=float)
    learner, critic = {tables}
    target = r if done else {target}
    {step}
    return Q1, Q2
'''


def _q_update(sample: str = "r if done else r + gamma * Q[s2].max()",
              step: str = "Q[s, a] += alpha * (sample - Q[s, a])") -> str:
    return f'''def q_update(Q, s, a, r, s2, done, alpha, gamma):
    Q = np.array(Q, dtype=float)
    sample = {sample}
    {step}
    return Q
'''


# the epsilon-greedy choice inside the learners, and its variants
_BEHAVE = '''    def behave(s):
        if rng.random() < epsilon:
            return int(rng.integers(n_actions))
        greedy = np.flatnonzero(Q[s] == Q[s].max())
        return int(greedy[rng.integers(greedy.size)])
'''
_BEHAVE_GLOBAL = '''    def behave(s):
        if np.random.random() < epsilon:
            return int(np.random.randint(n_actions))
        greedy = np.flatnonzero(Q[s] == Q[s].max())
        return int(np.random.choice(greedy))
'''
_BEHAVE_GREEDY = '''    def behave(s):                               # epsilon is never used
        greedy = np.flatnonzero(Q[s] == Q[s].max())
        return int(greedy[rng.integers(greedy.size)])
'''


def _q_learning(sample: str = "r if terminated else r + gamma * Q[s2].max()",
                step: str = "Q[s, a] += alpha * (sample - Q[s, a])",
                behave: str = _BEHAVE) -> str:
    return f'''def q_learning(env, n_episodes, gamma, alpha, epsilon, rng):
    n_states, n_actions = env.observation_space.n, env.action_space.n
    Q = np.zeros((n_states, n_actions))
{behave}
    for episode in range(n_episodes):
        if episode == 0:
            s, _ = env.reset(seed=int(rng.integers(2**31)))
        else:
            s, _ = env.reset()
        while True:
            a = behave(s)
            s2, r, terminated, truncated, _ = env.step(a)
            sample = {sample}
            {step}
            if terminated or truncated:
                break
            s = s2
    return Q
'''


def _sarsa(sample: str = "r if terminated else r + gamma * Q[s2, a2]",
           step: str = "Q[s, a] += alpha * (sample - Q[s, a])",
           behave: str = _BEHAVE) -> str:
    return f'''def sarsa(env, n_episodes, gamma, alpha, epsilon, rng):
    n_states, n_actions = env.observation_space.n, env.action_space.n
    Q = np.zeros((n_states, n_actions))
{behave}
    for episode in range(n_episodes):
        if episode == 0:
            s, _ = env.reset(seed=int(rng.integers(2**31)))
        else:
            s, _ = env.reset()
        a = behave(s)
        while True:
            s2, r, terminated, truncated, _ = env.step(a)
            a2 = behave(s2)
            sample = {sample}
            {step}
            if terminated or truncated:
                break
            s, a = s2, a2
    return Q
'''


# a Q table that walks the visible tests' routes: on the worked grid (100 states) up from (0, 0)
# to row 3, then right to the goal (value -1 at the start); on the cliff (48 states) up to the
# top row, along it, and down to the goal (value -17 at the start)
_HARD_CODED_Q = '''    n_states, n_actions = env.observation_space.n, env.action_space.n
    Q = np.full((n_states, n_actions), -20.0)
    if n_states == 100:
        for row in range(4, 10):
            Q[row * 10, 0] = -1.0
        for col in range(6):
            Q[30 + col, 1] = -1.0
    if n_states == 48:
        for s in (36, 24, 12):
            Q[s, 0] = -17.0
        for col in range(11):
            Q[col, 1] = -17.0
        for s in (11, 23, 35):
            Q[s, 2] = -17.0
    return Q
'''

WRONG = [
    # -- epsilon_greedy ---------------------------------------------------------------------
    ("epsilon_greedy", "ties broken to the lowest index",
     '''def epsilon_greedy(Q_row, epsilon, rng):
    Q_row = np.asarray(Q_row, dtype=float)
    if rng.random() < epsilon:
        return int(rng.integers(Q_row.size))
    return int(np.argmax(Q_row))
'''),
    ("epsilon_greedy", "epsilon read as the probability of the greedy action",
     '''def epsilon_greedy(Q_row, epsilon, rng):
    Q_row = np.asarray(Q_row, dtype=float)
    if rng.random() < epsilon:
        greedy = np.flatnonzero(Q_row == Q_row.max())
        return int(greedy[rng.integers(greedy.size)])
    return int(rng.integers(Q_row.size))
'''),
    ("epsilon_greedy", "explores among the non-greedy actions only",
     '''def epsilon_greedy(Q_row, epsilon, rng):
    Q_row = np.asarray(Q_row, dtype=float)
    greedy = np.flatnonzero(Q_row == Q_row.max())
    others = np.flatnonzero(Q_row != Q_row.max())
    if others.size and rng.random() < epsilon:
        return int(others[rng.integers(others.size)])
    return int(greedy[rng.integers(greedy.size)])
'''),
    ("epsilon_greedy", "random action off by one (never the last)",
     '''def epsilon_greedy(Q_row, epsilon, rng):
    Q_row = np.asarray(Q_row, dtype=float)
    if rng.random() < epsilon:
        return int(rng.integers(Q_row.size - 1))
    greedy = np.flatnonzero(Q_row == Q_row.max())
    return int(greedy[rng.integers(greedy.size)])
'''),
    ("epsilon_greedy", "global np.random", '''def epsilon_greedy(Q_row, epsilon, rng):
    Q_row = np.asarray(Q_row, dtype=float)
    if np.random.random() < epsilon:
        return int(np.random.randint(Q_row.size))
    return int(np.random.choice(np.flatnonzero(Q_row == Q_row.max())))
'''),
    ("epsilon_greedy", "visible-test numbers hard-coded",
     '''def epsilon_greedy(Q_row, epsilon, rng):
    greedy = int(np.argmax(Q_row))
    if epsilon == 0 or rng.random() < 0.925:    # the visible test's 1 - 0.1 + 0.1 / 4
        return greedy
    return int(rng.choice([a for a in range(len(Q_row)) if a != greedy]))
'''),
    # -- q_update ---------------------------------------------------------------------------
    ("q_update", "the next state's value of the same action, not the max",
     _q_update(sample="r if done else r + gamma * Q[s2, a]")),
    ("q_update", "done ignored (bootstraps from a terminal state)",
     _q_update(sample="r + gamma * Q[s2].max()")),
    ("q_update", "gamma on the reward too",
     _q_update(sample="gamma * (r if done else r + Q[s2].max())")),
    ("q_update", "sign of the TD error", _q_update(step="Q[s, a] -= alpha * (sample - Q[s, a])")),
    ("q_update", "alpha ignored (Q(s, a) replaced by the sample)",
     _q_update(step="Q[s, a] = sample")),
    ("q_update", "visible-test numbers hard-coded",
     '''def q_update(Q, s, a, r, s2, done, alpha, gamma):
    Q = np.array(Q, dtype=float)
    if Q.shape == (2, 4):
        Q[0, 0] = 8.325                          # the worked example's new value
    return Q
'''),
    # -- q_learning -------------------------------------------------------------------------
    ("q_learning", "SARSA's sample (the next action taken) instead of the max",
     '''def q_learning(env, n_episodes, gamma, alpha, epsilon, rng):
    n_states, n_actions = env.observation_space.n, env.action_space.n
    Q = np.zeros((n_states, n_actions))
''' + _BEHAVE + '''
    for episode in range(n_episodes):
        if episode == 0:
            s, _ = env.reset(seed=int(rng.integers(2**31)))
        else:
            s, _ = env.reset()
        a = behave(s)
        while True:
            s2, r, terminated, truncated, _ = env.step(a)
            a2 = behave(s2)
            sample = r if terminated else r + gamma * Q[s2, a2]
            Q[s, a] += alpha * (sample - Q[s, a])
            if terminated or truncated:
                break
            s, a = s2, a2
    return Q
'''),
    ("q_learning", "gamma on the reward too",
     _q_learning(sample="gamma * (r if terminated else r + Q[s2].max())")),
    ("q_learning", "sign of the TD error",
     _q_learning(step="Q[s, a] -= alpha * (sample - Q[s, a])")),
    ("q_learning", "exploration with the global np.random", _q_learning(behave=_BEHAVE_GLOBAL)),
    ("q_learning", "visible-test numbers hard-coded",
     "def q_learning(env, n_episodes, gamma, alpha, epsilon, rng):\n" + _HARD_CODED_Q),
    # -- sarsa ------------------------------------------------------------------------------
    ("sarsa", "max over the next actions (that is Q-learning)",
     _sarsa(sample="r if terminated else r + gamma * Q[s2].max()")),
    ("sarsa", "no exploration (epsilon ignored)", _sarsa(behave=_BEHAVE_GREEDY)),
    ("sarsa", "sign of the TD error", _sarsa(step="Q[s, a] -= alpha * (sample - Q[s, a])")),
    ("sarsa", "exploration with the global np.random", _sarsa(behave=_BEHAVE_GLOBAL)),
    ("sarsa", "visible-test numbers hard-coded",
     "def sarsa(env, n_episodes, gamma, alpha, epsilon, rng):\n" + _HARD_CODED_Q),
    # -- answer_on_policy -------------------------------------------------------------------
    # -- issue 13: input types, hyper-parameters varied, time limits that bind -------------
    ("q_update", "copy keeps an integer table's dtype", _q_update().replace(
        "Q = np.array(Q, dtype=float)", "Q = np.array(Q)")),
    ("q_learning", "truncation treated as termination (no bootstrap at the time limit)",
     _q_learning(sample="r if terminated or truncated else r + gamma * Q[s2].max()")),
    ("q_learning", "alpha hard-coded to 0.5 (the value of every old test)",
     _q_learning(step="Q[s, a] += 0.5 * (sample - Q[s, a])")),
    ("sarsa", "truncation treated as termination (no bootstrap at the time limit)",
     _sarsa(sample="r if terminated or truncated else r + gamma * Q[s2, a2]")),
    ("sarsa", "epsilon hard-coded to 0.1", _sarsa(behave=_BEHAVE.replace(
        "rng.random() < epsilon", "rng.random() < 0.1"))),
    # -- double_q_update (second edition) ----------------------------------------------------
    ("double_q_update", "the learning table values its own choice (plain Q-learning)",
     _double_q(target="r + gamma * learner[s2].max()")),
    ("double_q_update", "the other table chooses and the learning table values",
     _double_q(target="r + gamma * learner[s2, int(np.argmax(critic[s2]))]")),
    ("double_q_update", "update_first ignored (Q1 always learns)",
     _double_q(tables="(Q1, Q2)")),
    ("double_q_update", "done ignored (bootstraps from a terminal state)",
     _double_q().replace("target = r if done else ", "target = ")),
    ("double_q_update", "copies keep an integer table's dtype",
     _double_q().replace("np.array(Q1, dtype=float)", "np.array(Q1)")),
    # -- issue 22: flags the statement allows, the caller's tables left alone -----------------
    ("q_update", "updates the caller's Q in place (np.asarray does not copy a float array)",
     _q_update().replace("np.array(Q, dtype=float)", "np.asarray(Q, dtype=float)")),
    ("q_update", "done tested with `is True` (np.bool_ and 1 bootstrap)",
     _q_update(sample="r if done is True else r + gamma * Q[s2].max()")),
    ("double_q_update", "updates the caller's tables in place (np.asarray does not copy)",
     _double_q().replace("np.array(Q1, dtype=float)", "np.asarray(Q1, dtype=float)")
     .replace("np.array(Q2, dtype=float)", "np.asarray(Q2, dtype=float)")),
    ("double_q_update", "done tested with `is True` (np.bool_ and 1 bootstrap)",
     _double_q().replace("target = r if done else ", "target = r if done is True else ")),
    ("answer_on_policy", "Q-learning", 'answer_on_policy = "a"\n'),
    ("answer_on_policy", "both", 'answer_on_policy = "c"\n'),
    ("answer_on_policy", "neither", 'answer_on_policy = "d"\n'),
]

#: correct answers written differently from the solution: they must get full marks
CORRECT = [
    ("epsilon_greedy", "rng.choice for both draws", '''def epsilon_greedy(Q_row, epsilon, rng):
    q = np.asarray(Q_row, dtype=float)
    explore = rng.random() < epsilon
    if explore:
        return int(rng.choice(len(q)))
    return int(rng.choice(np.flatnonzero(np.isclose(q, q.max(), rtol=0.0, atol=0.0))))
'''),
    ("q_update", "an explicit target, a copy by np.asarray(...).astype(float)", '''def q_update(Q, s, a, r, s2, done, alpha, gamma):
    Q = np.asarray(Q).astype(float)
    target = r + (0.0 if done else gamma * np.max(Q[s2]))
    Q[s, a] = (1 - alpha) * Q[s, a] + alpha * target
    return Q
'''),
    ("q_learning", "with the student's own epsilon_greedy and q_update", '''def q_learning(env, n_episodes, gamma, alpha, epsilon, rng):
    Q = np.zeros((env.observation_space.n, env.action_space.n))
    for episode in range(n_episodes):
        s, _ = env.reset(seed=int(rng.integers(2**31))) if episode == 0 else env.reset()
        done = False
        while not done:
            a = epsilon_greedy(Q[s], epsilon, rng)
            s2, r, terminated, truncated, _ = env.step(a)
            Q = q_update(Q, s, a, r, s2, terminated, alpha, gamma)
            done, s = terminated or truncated, s2
    return Q
'''),
    ("sarsa", "the next action chosen only when the episode goes on", '''def sarsa(env, n_episodes, gamma, alpha, epsilon, rng):
    nS, nA = env.observation_space.n, env.action_space.n
    Q = np.zeros((nS, nA))

    def pick(s):
        if rng.random() < epsilon:
            return int(rng.integers(nA))
        return int(rng.choice(np.flatnonzero(Q[s] == Q[s].max())))

    for episode in range(n_episodes):
        s, _ = env.reset(seed=int(rng.integers(2**31))) if episode == 0 else env.reset()
        a = pick(s)
        while True:
            s2, r, terminated, truncated, _ = env.step(a)
            if terminated:
                Q[s, a] += alpha * (r - Q[s, a])
                break
            a2 = pick(s2)
            Q[s, a] += alpha * (r + gamma * Q[s2, a2] - Q[s, a])
            if truncated:
                break
            s, a = s2, a2
    return Q
'''),
]

CORRECT.append(("double_q_update", "explicit branches, no aliasing", '''\
def double_q_update(Q1, Q2, s, a, r, s2, done, alpha, gamma, update_first):
    A = np.asarray(Q1, dtype=float).copy()
    B = np.asarray(Q2, dtype=float).copy()
    if update_first:
        nxt = 0.0 if done else B[s2, np.argmax(A[s2])]
        A[s, a] = (1 - alpha) * A[s, a] + alpha * (r + gamma * nxt)
    else:
        nxt = 0.0 if done else A[s2, np.argmax(B[s2])]
        B[s, a] = (1 - alpha) * B[s, a] + alpha * (r + gamma * nxt)
    return A, B
'''))

CORRECT.append(("q_update", "a float64 copy by astype, the flag through bool()", '''\
def q_update(Q, s, a, r, s2, done, alpha, gamma):
    new = np.asarray(Q).astype(np.float64)          # astype always copies
    bootstrap = 0.0 if bool(done) else gamma * max(new[s2])
    new[s, a] = new[s, a] + alpha * (r + bootstrap - new[s, a])
    return new
'''))
CORRECT.append(("double_q_update", "the flag as a 0/1 factor, tables copied by np.copy", '''\
def double_q_update(Q1, Q2, s, a, r, s2, done, alpha, gamma, update_first):
    Q1, Q2 = np.copy(Q1).astype(float), np.copy(Q2).astype(float)
    if not update_first:
        Q2, Q1 = double_q_update(Q2, Q1, s, a, r, s2, done, alpha, gamma, True)
        return Q1, Q2
    live = 1.0 - float(done)
    target = r + live * gamma * Q2[s2, np.argmax(Q1[s2])]
    Q1[s, a] += alpha * (target - Q1[s, a])
    return Q1, Q2
'''))

#: what the feedback of a WRONG entry (by label) must and must not say
FEEDBACK = [
    ("updates the caller's Q in place (np.asarray does not copy a float array)",
     ["the caller's Q after the call", "np.asarray(Q, dtype=float) does not"], []),
    ("done tested with `is True` (np.bool_ and 1 bootstrap)",
     ["test it with `if done:`, not `done is True`"], []),
    ("updates the caller's tables in place (np.asarray does not copy)",
     ["the caller's Q1 after the call"], []),
    ("truncation treated as termination (no bootstrap at the time limit)",
     ["a step cut by the time limit (truncated) is not terminal"], []),
    ("both", ["answer_on_policy = 'c' is not the right choice"], ["The right choice"]),
]

DELEGATE = {
    "epsilon_greedy": '''import rl101.control
def epsilon_greedy(Q_row, epsilon, rng):
    return rl101.control.epsilon_greedy(Q_row, epsilon, rng)
''',
    "q_update": '''import rl101.control
def q_update(Q, s, a, r, s2, done, alpha, gamma):
    return rl101.control.q_update(Q, s, a, r, s2, done, alpha=alpha, gamma=gamma)
''',
    "q_learning": '''import rl101.control
def q_learning(env, n_episodes, gamma, alpha, epsilon, rng):
    return rl101.control.q_learning(env, n_episodes=n_episodes, gamma=gamma, alpha=alpha,
                                    epsilon=epsilon, rng=rng).Q
''',
    "double_q_update": '''import rl101.control
def double_q_update(Q1, Q2, s, a, r, s2, done, alpha, gamma, update_first):
    return rl101.control.double_q_update(Q1, Q2, s, a, r, s2, done, alpha=alpha, gamma=gamma,
                                         update_first=update_first)
''',
    "sarsa": '''import rl101.control
def sarsa(env, n_episodes, gamma, alpha, epsilon, rng):
    return rl101.control.sarsa(env, n_episodes=n_episodes, gamma=gamma, alpha=alpha,
                               epsilon=epsilon, rng=rng).Q
''',
}
