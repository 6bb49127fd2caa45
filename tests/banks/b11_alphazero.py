"""Typical wrong answers to the chapter 11 exercises (course/source/11-alphazero).

Each ``WRONG`` entry replaces one solution cell; it must lose the points of that exercise's test
cells (and only those). Each ``DELEGATE`` entry calls rl101's reference instead; it must score
0. ``CORRECT`` entries are right answers written another way: full marks. The slips are the
ones the chapter warns about: the count N where the square root of the total belongs, the
missing 1 + N, the opponent's sign forgotten in the backup, the cross-entropy reversed, the L2
term missing, tau = 0 without its ties, an overflow at large counts, the outcome seen from the
first player instead of each mover.
"""

ASSIGNMENT = "11-alphazero"

#: solution grade_id -> the function or variable that the cell defines
FUNCTIONS = {
    "puct_scores": "puct_scores",
    "select_move": "select_move",
    "backup": "backup",
    "visit_policy": "visit_policy",
    "alphazero_loss": "alphazero_loss",
    "mcts": "mcts",
    "z_targets": "z_targets",
    "answer_search": "answer_search",
}


def _puct(body: str) -> str:
    return f'''def puct_scores(Q, N, P, c_puct):
    Q, N, P = (np.asarray(x, dtype=float) for x in (Q, N, P))
    return {body}
'''


def _select(unvisited: str = "int(np.argmax(np.where(legal, P, -np.inf)))",
            pick: str = "int(np.argmax(np.where(legal, scores, -np.inf)))",
            bonus: str = "np.sqrt(N.sum()) / (1.0 + N)") -> str:
    return f'''def select_move(Q, N, P, c_puct, legal):
    Q, N, P = (np.asarray(x, dtype=float) for x in (Q, N, P))
    legal = np.asarray(legal, dtype=bool)
    if N.sum() == 0:
        return {unvisited}
    scores = Q + c_puct * P * {bonus}
    return {pick}
'''


def _backup(start: str = "-1.0", flip: str = "sign = -sign", count: str = "N[node, a] += 1",
            order: str = "reversed(path)") -> str:
    return f'''def backup(N, W, path, value):
    sign = {start}
    for node, a in {order}:
        {count}
        W[node, a] += sign * value
        {flip}
'''


def _visits(zero: str = "(N == N.max()).astype(float)",
            power: str = "(N / N.max()) ** (1.0 / tau)", norm: str = "pi / pi.sum()") -> str:
    return f'''def visit_policy(N, tau):
    N = np.asarray(N, dtype=float)
    if tau == 0:
        pi = {zero}
    else:
        pi = {power}
    return {norm}
'''


def _loss(policy: str = "-(pi * torch.log_softmax(logits, dim=1)).sum(dim=1).mean()",
          value_: str = "((z - value) ** 2).mean()",
          l2: str = "c * sum((p ** 2).sum() for p in params)") -> str:
    return f'''def alphazero_loss(logits, value, pi, z, params, c):
    return {value_} + {policy} + {l2}
'''


_MCTS = '''def mcts(game, state, n_simulations, c_puct, rng):
    def new_node(s):
        value = game.terminal_value(s)
        moves = [] if value is not None else game.legal_moves(s)
        k = len(moves)
        return {{"state": s, "value": value, "moves": moves, "N": [0] * k, "W": [0.0] * k,
                "P": [1.0 / k] * k if k else [], "child": [None] * k}}

    def rollout(s):
        sign = 1.0
        while game.terminal_value(s) is None:
            moves = game.legal_moves(s)
            s = game.play(s, moves[{draw}])
            sign = -sign
        return {rollout_value}

    root = new_node(state)
    for _ in range(n_simulations):
        node, path = root, []
        while True:
            total = sum(node["N"])
            if total == 0:
                i = 0
            else:
                best = -math.inf
                for j, n in enumerate(node["N"]):
                    q = node["W"][j] / n if n > 0 else 0.0
                    score = q + c_puct * node["P"][j] * {bonus}
                    if score > best:
                        i, best = j, score
            path.append((node, i))
            child = node["child"][i]
            if child is None:
                child = new_node(game.play(node["state"], node["moves"][i]))
                node["child"][i] = child
                v = child["value"] if child["value"] is not None else rollout(child["state"])
                break
            if child["value"] is not None:
                v = child["value"]
                break
            node = child
        sign = -1.0
        for nd, j in reversed(path):
            nd["N"][j] += 1
            nd["W"][j] += sign * v
            {flip}
    N = np.zeros(9)
    for j, a in enumerate(root["moves"]):
        N[a] = root["N"][j]
    return N
'''


def _mcts(draw: str = "rng.integers(len(moves))", rollout_value: str =
          "sign * game.terminal_value(s)", bonus: str = "math.sqrt(total) / (1 + n)",
          flip: str = "sign = -sign") -> str:
    return _MCTS.format(draw=draw, rollout_value=rollout_value, bonus=bonus, flip=flip)


def _z(body: str) -> str:
    return f'''def z_targets(game, states, final_state):
    v = game.terminal_value(final_state)
    T = len(states)
    return np.array({body}, dtype=float)
'''


WRONG = [
    ("select_move", "sqrt(sum N + 1) at visited nodes (the unvisited rule then holds by itself)",
     '''def select_move(Q, N, P, c_puct, legal):
    Q, N, P = (np.asarray(x, dtype=float) for x in (Q, N, P))
    scores = Q + c_puct * P * np.sqrt(N.sum() + 1) / (1.0 + N)
    return int(np.argmax(np.where(np.asarray(legal, dtype=bool), scores, -np.inf)))
'''),
    ("visit_policy", "small temperatures treated as greedy (the first of tied moves)",
     '''def visit_policy(N, tau):
    N = np.asarray(N, dtype=float)
    if tau == 0:
        pi = (N == N.max()).astype(float)
    else:
        pi = (N / N.max()) ** (1.0 / tau)
        if tau < 0.015:                       # "almost greedy": keep the first of the tied
            pi[np.flatnonzero(N == N.max())[1:]] = 0.0
    return pi / pi.sum()
'''),
    # -- puct_scores -----------------------------------------------------------------------
    ("puct_scores", "N instead of sqrt(sum N)", _puct("Q + c_puct * P * N.sum() / (1.0 + N)")),
    ("puct_scores", "missing 1 + N", _puct("Q + c_puct * P * np.sqrt(N.sum())")),
    ("puct_scores", "sqrt of the move's own N",
     _puct("Q + c_puct * P * np.sqrt(N) / (1.0 + N)")),
    ("puct_scores", "c_puct on Q too", _puct("c_puct * (Q + P * np.sqrt(N.sum()) / (1.0 + N))")),
    # -- select_move -----------------------------------------------------------------------
    ("select_move", "illegal moves not masked",
     _select(pick="int(np.argmax(scores))")),
    ("select_move", "no rule at an unvisited node (all scores 0: the first legal move)",
     _select(unvisited="int(np.argmax(np.where(legal, 0.0, -np.inf)))")),
    ("select_move", "ties to the highest index",
     _select(pick="int(len(scores) - 1 - np.argmax(np.where(legal, scores, -np.inf)[::-1]))")),
    ("select_move", "missing 1 + N in the selection", _select(bonus="np.sqrt(N.sum()) / np.maximum(N, 1.0)")),
    # -- backup ----------------------------------------------------------------------------
    ("backup", "the opponent's sign forgotten", _backup(start="1.0", flip="pass")),
    ("backup", "signs the other way round (+v on the last edge)", _backup(start="1.0")),
    ("backup", "N not counted", _backup(count="pass")),
    ("backup", "signs alternate from the root instead of the leaf",
     _backup(order="path")),
    # -- visit_policy ----------------------------------------------------------------------
    ("visit_policy", "exponent tau instead of 1 / tau", _visits(power="(N / N.max()) ** tau")),
    ("visit_policy", "tau = 0 picks the first most visited move only",
     _visits(zero="np.eye(len(N))[int(np.argmax(N))]")),
    ("visit_policy", "overflows at large counts (N ** (1 / tau) directly)",
     _visits(power="N ** (1.0 / tau)")),
    ("visit_policy", "not normalised", _visits(norm="pi")),
    # -- alphazero_loss --------------------------------------------------------------------
    ("alphazero_loss", "cross-entropy reversed (p log pi)",
     _loss(policy="-(torch.softmax(logits, dim=1) * torch.log(pi)).sum(dim=1).mean()")),
    ("alphazero_loss", "L2 missing", _loss(l2="0.0 * c")),
    ("alphazero_loss", "summed over the batch", _loss(
        policy="-(pi * torch.log_softmax(logits, dim=1)).sum()",
        value_="((z - value) ** 2).sum()")),
    ("alphazero_loss", "computed in numpy (no gradient)", '''def alphazero_loss(logits, value, pi, z, params, c):
    lg = logits.detach().numpy()
    log_p = lg - np.log(np.exp(lg).sum(1, keepdims=True))
    total = (((z - value).detach().numpy()) ** 2).mean() - (pi.numpy() * log_p).sum(1).mean()
    return torch.tensor(total + c * sum(float((p.detach() ** 2).sum()) for p in params))
'''),
    # -- mcts ------------------------------------------------------------------------------
    ("mcts", "the opponent's sign forgotten in the backup", _mcts(flip="pass")),
    ("mcts", "N instead of sqrt(sum N) in the search", _mcts(bonus="total / (1 + n)")),
    ("mcts", "the rollout's value not sign-corrected",
     _mcts(rollout_value="game.terminal_value(s)")),
    ("mcts", "global np.random in the rollouts", _mcts(draw="np.random.randint(len(moves))")),
    # -- z_targets -------------------------------------------------------------------------
    ("z_targets", "z from the first player's point of view",
     _z("[(-v if T % 2 == 1 else v)] * T")),
    ("z_targets", "the same z for every state", _z("[v] * T")),
    ("z_targets", "sign off by one ply", _z("[-v if (T - t) % 2 == 0 else v for t in range(T)]")),
    # -- answer_search ---------------------------------------------------------------------
    ("answer_search", "rollouts", 'answer_search = "a"\n'),
    ("answer_search", "optimal", 'answer_search = "c"\n'),
    ("answer_search", "uniform", 'answer_search = "d"\n'),
]

DELEGATE = {
    "puct_scores": '''import rl101.alphazero
def puct_scores(Q, N, P, c_puct):
    return rl101.alphazero.puct_scores(Q, N, P, c_puct)
''',
    "select_move": '''from rl101.alphazero import select_action
def select_move(Q, N, P, c_puct, legal):
    return select_action(Q, N, P, c_puct, legal)
''',
    "backup": '''import rl101.alphazero as _az
def backup(N, W, path, value):
    _az.backup(N, W, path, value)
''',
    "visit_policy": '''import rl101.alphazero
def visit_policy(N, tau):
    return rl101.alphazero.visit_policy(N, tau)
''',
    "alphazero_loss": '''import rl101.alphazero
def alphazero_loss(logits, value, pi, z, params, c):
    return rl101.alphazero.alphazero_loss(logits, value, pi, z, params=params, c=c)
''',
    "mcts": '''import rl101.alphazero
def mcts(game, state, n_simulations, c_puct, rng):
    return rl101.alphazero.mcts_python(game, state, n_simulations=n_simulations,
                                       c_puct=c_puct, rng=rng, rollout=True)
''',
    "z_targets": '''import rl101.alphazero
def z_targets(game, states, final_state):
    rl101.alphazero.visit_policy([1.0], 1.0)
    v = game.terminal_value(final_state)
    T = len(states)
    return np.array([v if (T - t) % 2 == 0 else -v for t in range(T)], dtype=float)
''',
}

CORRECT = [
    ("puct_scores", "a loop over the moves with math.sqrt", '''def puct_scores(Q, N, P, c_puct):
    total = math.sqrt(float(sum(N)))
    return np.array([q + c_puct * p * total / (1 + n) for q, n, p in zip(Q, N, P)])
'''),
    ("select_move", "a loop, strict > for the lowest index", '''def select_move(Q, N, P, c_puct, legal):
    total = float(sum(N))
    best, best_score = None, -math.inf
    for a in range(len(N)):
        if not legal[a]:
            continue
        if total == 0:
            score = P[a]
        else:
            score = Q[a] + c_puct * P[a] * math.sqrt(total) / (1 + N[a])
        if score > best_score:
            best, best_score = a, score
    return best
'''),
    ("backup", "the sign from the distance to the leaf", '''def backup(N, W, path, value):
    L = len(path)
    for k, (node, a) in enumerate(path):
        N[node, a] += 1
        W[node, a] += value * (-1) ** (L - k)
'''),
    ("visit_policy", "with logarithms", '''def visit_policy(N, tau):
    N = np.asarray(N, dtype=float)
    if tau == 0:
        best = np.flatnonzero(N == N.max())
        pi = np.zeros(len(N))
        pi[best] = 1.0 / len(best)
        return pi
    with np.errstate(divide="ignore"):
        logits = np.log(N) / tau
    w = np.exp(logits - logits.max())
    return w / w.sum()
'''),
    ("alphazero_loss", "F.cross_entropy with soft targets and an explicit loop",
     '''def alphazero_loss(logits, value, pi, z, params, c):
    ce = torch.nn.functional.cross_entropy(logits, pi)
    mse = torch.nn.functional.mse_loss(value, z)
    l2 = 0.0
    for p in params:
        l2 = l2 + (p * p).sum()
    return mse + ce + c * l2
'''),
    ("z_targets", "walking back from the end", '''def z_targets(game, states, final_state):
    z = np.zeros(len(states))
    v = -game.terminal_value(final_state)          # the last mover's outcome
    for t in range(len(states) - 1, -1, -1):
        z[t] = v
        v = -v
    return z
'''),
]

#: what the feedback of a WRONG entry (by label) must and must not say
FEEDBACK = [
    ("N instead of sqrt(sum N)", ["not its square root"], []),
    ("missing 1 + N", ["the denominator is 1 + N(s, a)"], []),
    ("missing 1 + N in the selection", ["select_move's bonus divides by 1 + N(s, a)"], []),
    ("the opponent's sign forgotten", ["the sign alternates per ply"], []),
    ("cross-entropy reversed (p log pi)", ["the cross-entropy is reversed"], []),
    ("L2 missing", ["the L2 term c ||theta||^2 is missing"], []),
    ("z from the first player's point of view", ["the sign alternates"], []),
    ("rollouts", ["answer_search = 'a' is not the right choice"], ["The right choice"]),
    # every hint of the test cells, fed its mistake
    ("sqrt(sum N + 1) at visited nodes (the unvisited rule then holds by itself)",
     ["with the node's total visits, not sum N + 1"], []),
    ("small temperatures treated as greedy (the first of tied moves)",
     ["the most visited moves, not the first of them"], []),
    ("sqrt of the move's own N", ["the numerator is the square root of the node's total visits"],
     []),
    ("c_puct on Q too", ["c_puct multiplies the bonus only, not Q"], []),
    ("illegal moves not masked", ["An illegal move must never be selected"], []),
    ("no rule at an unvisited node (all scores 0: the first legal move)",
     ["follow the prior (its argmax)"], []),
    ("ties to the highest index", ["Ties go to the lowest index"], []),
    ("signs the other way round (+v on the last edge)", ["the signs are the other way round"],
     []),
    ("N not counted", ["Add 1 to N of every edge of the path"], []),
    ("exponent tau instead of 1 / tau", ["the exponent is 1 / tau, not tau"], []),
    ("not normalised", ["normalise: the probabilities must sum to 1 (divide the weights"], []),
    ("tau = 0 picks the first most visited move only",
     ["the most visited moves, not the first of them"], []),
    ("summed over the batch", ["average the first two terms over the batch (mean)"], []),
    ("computed in numpy (no gradient)", ["must return a torch scalar that backward()"], []),
    ("the opponent's sign forgotten in the backup", ["Check the signs of the backup"], []),
    ("global np.random in the rollouts", ["All the randomness must come from rng"], []),
    ("the same z for every state", ["the same value for every state"], []),
    ("sign off by one ply", ["the final state's value is for the player to move there"], []),
    ("optimal", ["answer_search = 'c' is not the right choice"], ["The right choice"]),
    ("uniform", ["answer_search = 'd' is not the right choice"], ["The right choice"]),
]
