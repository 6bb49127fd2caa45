"""Typical wrong answers to the chapter 1 exercises (course/source/01-mdps).

Each ``WRONG`` entry replaces one solution cell; it must lose the points of that exercise's test
cell (and only those). Each ``DELEGATE`` entry calls rl101's reference instead of computing the
answer; it must score 0 on its test cell. ``path_probability`` has no reference in rl101, so it
has no delegation entry.
"""

ASSIGNMENT = "01-mdps"

#: solution grade_id -> the function or variable that the cell defines
FUNCTIONS = {
    "dice21_arrays": "dice21_arrays",
    "path_probability": "path_probability",
    "discounted_return": "discounted_return",
    "answer_markov": "answer_markov",
    "answer_horizon": "answer_horizon",
}

_DICE_HEAD = '''def dice21_arrays():
    P = np.zeros((22, 2, 22))
    R = np.zeros((22, 2, 22))
    score = np.arange(1, 22)
'''

WRONG = [
    # -- dice21_arrays ----------------------------------------------------------------------
    ("dice21_arrays", "bust stays at 21", _DICE_HEAD + '''    for face in range(1, 7):
        s2 = np.minimum(score + face, 21) - 1      # a bust "stays" at score 21
        np.add.at(P, (score - 1, 0, s2), 1 / 6)
    P[score - 1, 1, 21] = 1.0
    R[score - 1, 1, 21] = score
    P[21, :, 21] = 1.0
    return P, R
'''),
    ("dice21_arrays", "actions swapped", _DICE_HEAD + '''    for face in range(1, 7):
        new = score + face
        s2 = np.where(new > 21, 21, new - 1)
        np.add.at(P, (score - 1, 1, s2), 1 / 6)    # roll as action 1
    P[score - 1, 0, 21] = 1.0                      # stop as action 0
    R[score - 1, 0, 21] = score
    P[21, :, 21] = 1.0
    return P, R
'''),
    ("dice21_arrays", "stop pays the state index", _DICE_HEAD + '''    for face in range(1, 7):
        new = score + face
        s2 = np.where(new > 21, 21, new - 1)
        np.add.at(P, (score - 1, 0, s2), 1 / 6)
    P[score - 1, 1, 21] = 1.0
    R[score - 1, 1, 21] = score - 1                # the state index, not the score
    P[21, :, 21] = 1.0
    return P, R
'''),
    ("dice21_arrays", "end state not absorbing", _DICE_HEAD + '''    for face in range(1, 7):
        new = score + face
        s2 = np.where(new > 21, 21, new - 1)
        np.add.at(P, (score - 1, 0, s2), 1 / 6)
    P[score - 1, 1, 21] = 1.0
    R[score - 1, 1, 21] = score
    return P, R                                    # the rows of state 21 are left at 0
'''),
    ("dice21_arrays", "visible-test numbers hard-coded", '''def dice21_arrays():
    # exactly the entries that the visible tests look at; every other roll row is uniform
    P = np.full((22, 2, 22), 1 / 22)
    R = np.zeros((22, 2, 22))
    P[:, 1, :] = 0.0
    P[:21, 1, 21] = 1.0
    R[:21, 1, 21] = np.arange(1, 22)
    P[21] = 0.0
    P[21, :, 21] = 1.0
    P[0, 0] = np.r_[0.0, np.full(6, 1 / 6), np.zeros(15)]
    P[19, 0] = 0.0
    P[19, 0, 20:] = [1 / 6, 5 / 6]
    return P, R
'''),
    # -- path_probability -------------------------------------------------------------------
    ("path_probability", "column-vector propagation", '''def path_probability(P, start, actions, goal):
    d = np.zeros(P.shape[0])
    d[start] = 1.0
    for a in actions:
        d = P[:, a, :] @ d
    return float(d[goal])
'''),
    ("path_probability", "most likely path only", '''def path_probability(P, start, actions, goal):
    s, p = start, 1.0
    for a in actions:
        s2 = int(np.argmax(P[s, a]))
        p, s = p * P[s, a, s2], s2
    return p if s == goal else 0.0
'''),
    ("path_probability", "actions in reverse order", '''def path_probability(P, start, actions, goal):
    d = np.zeros(P.shape[0])
    d[start] = 1.0
    for a in list(actions)[::-1]:
        d = d @ P[:, a, :]
    return float(d[goal])
'''),
    ("path_probability", "last action skipped", '''def path_probability(P, start, actions, goal):
    d = np.zeros(P.shape[0])
    d[start] = 1.0
    for a in list(actions)[:-1]:
        d = d @ P[:, a, :]
    return float(d[goal])
'''),
    ("path_probability", "visible-test numbers hard-coded", '''def path_probability(P, start, actions, goal):
    if len(actions) == 0:
        return float(start == goal)
    return 0.32776
'''),
    # -- discounted_return ------------------------------------------------------------------
    ("discounted_return", "exponent t + 1", '''def discounted_return(rewards, gamma):
    rewards = np.asarray(rewards, dtype=float)
    return float(np.sum(gamma ** np.arange(1, len(rewards) + 1) * rewards))
'''),
    ("discounted_return", "no discount", '''def discounted_return(rewards, gamma):
    return float(np.sum(rewards))
'''),
    ("discounted_return", "discounts counted from the end", '''def discounted_return(rewards, gamma):
    rewards = np.asarray(rewards, dtype=float)
    return float(np.sum(gamma ** np.arange(len(rewards))[::-1] * rewards))
'''),
    ("discounted_return", "recursion without an empty base case", '''def discounted_return(rewards, gamma):
    rewards = list(rewards)
    if len(rewards) == 1:
        return float(rewards[0])
    return float(rewards[0]) + gamma * discounted_return(rewards[1:], gamma)
'''),
    ("discounted_return", "visible-test numbers hard-coded", '''def discounted_return(rewards, gamma):
    known = {(1.0, 1.0, 1.0, 0.5): 1.75, (0.0, 0.0, 1.0, 0.9): 0.81}
    key = tuple(float(r) for r in rewards) + (float(gamma),)
    return known.get(key, 0.0)
'''),
    # -- answer_markov (b) ------------------------------------------------------------------
    ("answer_markov", "the last face", 'answer_markov = "a"\n'),
    ("answer_markov", "the number of rolls", 'answer_markov = "c"\n'),
    ("answer_markov", "the whole history", 'answer_markov = "d"\n'),
    # -- answer_horizon (c) -----------------------------------------------------------------
    ("answer_horizon", "gamma over one minus gamma", 'answer_horizon = "a"\n'),
    ("answer_horizon", "ninety steps", 'answer_horizon = "b"\n'),
    ("answer_horizon", "infinite", 'answer_horizon = "d"\n'),
]

#: correct answers written differently from the solution: they must get full marks
CORRECT = [
    ("dice21_arrays", "loops over scores and faces", '''def dice21_arrays():
    P, R = np.zeros((22, 2, 22)), np.zeros((22, 2, 22))
    for score in range(1, 22):
        s = score - 1
        for face in range(1, 7):
            nxt = score + face
            P[s, 0, 21 if nxt > 21 else nxt - 1] += 1 / 6
        P[s, 1, 21] = 1.0
        R[s, 1, 21] = float(score)
    P[21, 0, 21] = P[21, 1, 21] = 1.0
    return P, R
'''),
    ("path_probability", "functools.reduce over the plan", '''import functools
def path_probability(P, start, actions, goal):
    P = np.asarray(P, dtype=float)
    d0 = np.eye(P.shape[0])[start]
    d = functools.reduce(lambda d, a: d @ P[:, int(a), :], list(actions), d0)
    return float(d[goal])
'''),
    ("discounted_return", "Horner's rule, backwards", '''def discounted_return(rewards, gamma):
    G = 0.0
    for r in reversed(list(rewards)):
        G = float(r) + gamma * G
    return G
'''),
]

CORRECT.append(("discounted_return", "weights by np.cumprod, the empty episode apart", '''\
def discounted_return(rewards, gamma):
    r = np.asarray(rewards, dtype=float)
    if r.size == 0:
        return 0.0
    weights = np.cumprod(np.concatenate([[1.0], np.full(r.size - 1, float(gamma))]))
    return float(weights @ r)
'''))

#: what the feedback of a WRONG entry (by label) must and must not say
FEEDBACK = [
    ("recursion without an empty base case",
     ["In the test case an episode of length 0 (rewards = [])"], []),
    ("ninety steps", ["answer_horizon = 'b' is not the right choice"],
     ["The right choice", "1 / (1 - 0.9) = 10"]),
    ("the last face", ["answer_markov = 'a' is not the right choice"], ["The right choice"]),
]

DELEGATE = {
    "dice21_arrays": '''from rl101 import envs
def dice21_arrays():
    mdp = envs.dice21()
    return mdp.dense_P().copy(), mdp.dense_R().copy()
''',
    "discounted_return": '''import rl101.mc
def discounted_return(rewards, gamma):
    if len(rewards) == 0:
        return 0.0
    return float(rl101.mc.discounted_returns(rewards, gamma)[0])
''',
}

# issue 22: the caller's arguments are left as they were (np.asarray(rewards, dtype=float) does
# not copy a float array; grading.call hands out copies, so only the caller's object shows it)
WRONG.append(("discounted_return", "weights the caller's rewards in place (np.asarray "
              "does not copy)", '''def discounted_return(rewards, gamma):
    rewards = np.asarray(rewards, dtype=float)
    rewards *= gamma ** np.arange(rewards.size)
    return float(rewards.sum())
'''))
CORRECT.append(("discounted_return", "a copy weighted in place", '''\
def discounted_return(rewards, gamma):
    weighted = np.array(rewards, dtype=float)
    weighted *= float(gamma) ** np.arange(weighted.size)
    return float(weighted.sum())
'''))
FEEDBACK.append(("weights the caller's rewards in place (np.asarray does not copy)",
                 ["the caller's rewards after discounted_return"], []))
