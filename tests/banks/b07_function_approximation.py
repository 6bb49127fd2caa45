"""Typical wrong answers to the chapter 7 exercises (course/source/07-function-approximation).

Each ``WRONG`` entry replaces one solution cell; it must lose the points of that exercise's test
cell (and only those). Each ``DELEGATE`` entry calls rl101's reference instead of computing the
answer; it must score 0 on its test cell. The lecture decks' own slips are here: the SCOOL
deck's "computing V by gradient descent" (the wrong state, the wrong sign) and the RL 101
deck's argmax where least squares minimise.
"""

ASSIGNMENT = "07-function-approximation"

#: solution grade_id -> the function or variable that the cell defines
FUNCTIONS = {
    "tile_coder": "tile_coder",
    "semi_gradient_td0_update": "semi_gradient_td0_update",
    "lstd": "lstd",
    "lsq_q_iteration": "lsq_q_iteration",
    "project": "project",
    "answer_triad": "answer_triad",
}


def _tiles(clip: str = "np.clip(points, low, high)",
           offsets: str = "((t * (2 * np.arange(K) + 1)) % n_tilings) / n_tilings",
           coords: str = "np.floor(u[:, None, :] + offsets).astype(int)",
           base: str = "n_tiles + 1",
           block: str = "np.arange(n_tilings) * per_tiling") -> str:
    """The tile coder with one line changed."""
    return f'''def tile_coder(points, low, high, n_tiles, n_tilings):
    points = np.atleast_2d(np.asarray(points, dtype=float))
    low, high = np.asarray(low, dtype=float), np.asarray(high, dtype=float)
    K = low.size
    width = (high - low) / n_tiles
    t = np.arange(n_tilings)[:, None]
    offsets = {offsets}
    u = ({clip} - low) / width
    coords = {coords}
    strides = ({base}) ** np.arange(K)
    per_tiling = ({base}) ** K
    return coords @ strides + {block}
'''


def _sg(target: str = "r if done else r + gamma * (w @ x2)",
        step: str = "w + alpha * (target - w @ x) * x") -> str:
    return f'''def semi_gradient_td0_update(w, x, r, x2, done, alpha, gamma):
    w = np.array(w, dtype=float)
    x, x2 = np.asarray(x, dtype=float), np.asarray(x2, dtype=float)
    target = {target}
    return {step}
'''


def _lstd(next_rows: str = "X2 * (~np.asarray(done, dtype=bool))[:, None]",
          A: str = "X.T @ (X - gamma * X2)", b: str = "X.T @ r") -> str:
    return f'''def lstd(X, r, X2, done, gamma):
    X, X2 = np.asarray(X, dtype=float), np.asarray(X2, dtype=float)
    r = np.asarray(r, dtype=float)
    X2 = {next_rows}
    A = {A}
    b = {b}
    return np.linalg.solve(A, b)
'''


def _lsqi(q_next: str = "(X2 @ theta.T).max(axis=1)",
          target: str = "r + gamma * np.where(done, 0.0, q_next)",
          fit: str = "np.linalg.lstsq(X[rows], target[rows], rcond=None)[0]",
          loop: str = "range(n_iter)") -> str:
    return f'''def lsq_q_iteration(X, a, r, X2, done, n_actions, gamma, n_iter):
    X, X2 = np.asarray(X, dtype=float), np.asarray(X2, dtype=float)
    a, r = np.asarray(a), np.asarray(r, dtype=float)
    done = np.asarray(done, dtype=bool)
    theta = np.zeros((n_actions, X.shape[1]))
    for _ in {loop}:
        q_next = {q_next}
        target = {target}
        new = np.zeros_like(theta)
        for b in range(n_actions):
            rows = a == b
            if rows.any():
                new[b] = {fit}
        theta = new
    return theta
'''


def _project(body: str) -> str:
    return f'''def project(v, Phi, mu):
    v, Phi, mu = (np.asarray(z, dtype=float) for z in (v, Phi, mu))
{body}'''


WRONG = [
    # -- tile_coder -------------------------------------------------------------------------
    ("tile_coder", "offsets subtracted instead of added",
     _tiles(coords="np.floor(u[:, None, :] - offsets).astype(int) % (n_tiles + 1)")),
    ("tile_coder", "tiles per dimension n instead of n + 1 (the upper edge spills over)",
     _tiles(base="n_tiles")),
    ("tile_coder", "the upper tiles merged: coordinates clipped to n - 1",
     _tiles(coords="np.minimum(np.floor(u[:, None, :] + offsets).astype(int), n_tiles - 1)")),
    ("tile_coder", "points outside the box not clipped", _tiles(clip="points")),
    ("tile_coder", "uniform offsets t / T in every dimension (not asymmetric)",
     _tiles(offsets="np.repeat(t / n_tilings, K, axis=1)")),
    ("tile_coder", "all tilings share one block of indices", _tiles(block="0")),
    ("tile_coder", "offsets forgotten: every tiling is the same grid",
     _tiles(coords="np.floor(u[:, None, :] + 0 * offsets).astype(int)")),
    # -- semi_gradient_td0_update -----------------------------------------------------------
    ("semi_gradient_td0_update", "the SCOOL deck's sign: w - alpha delta x",
     _sg(step="w - alpha * (target - w @ x) * x")),
    ("semi_gradient_td0_update", "the SCOOL deck's V(x_{t+1}): updated along x(s')",
     _sg(step="w + alpha * (target - w @ x) * x2")),
    ("semi_gradient_td0_update", "bootstraps through a terminal state (done ignored)",
     _sg(target="r + gamma * (w @ x2)")),
    ("semi_gradient_td0_update", "full (residual) gradient: differentiates the target too",
     _sg(step="w + alpha * (target - w @ x) * (x - (0.0 if done else gamma) * x2)")),
    ("semi_gradient_td0_update", "gamma on the reward too",
     _sg(target="gamma * (r if done else r + w @ x2)")),
    ("semi_gradient_td0_update", "`done is True`: an np.bool_ or 0/1 flag bootstraps through the end",
     _sg(target="r if done is True else r + gamma * (w @ x2)")),
    ("semi_gradient_td0_update", "updates the caller's w in place (w += ...)",
     '''def semi_gradient_td0_update(w, x, r, x2, done, alpha, gamma):
    x, x2 = np.asarray(x, dtype=float), np.asarray(x2, dtype=float)
    target = r if done else r + gamma * (w @ x2)
    w += alpha * (target - w @ x) * x
    return w
'''),
    ("semi_gradient_td0_update", "np.zeros_like(w): integer weights truncated",
     '''def semi_gradient_td0_update(w, x, r, x2, done, alpha, gamma):
    x, x2 = np.asarray(x, dtype=float), np.asarray(x2, dtype=float)
    target = r if done else r + gamma * (w @ x2)
    new = np.zeros_like(w)
    new[:] = w + alpha * (target - w @ x) * x
    return new
'''),
    # -- lstd -------------------------------------------------------------------------------
    ("lstd", "terminal next states keep their features (done ignored)", _lstd(next_rows="X2")),
    ("lstd", "A transposed: (X - gamma X2)^T X", _lstd(A="(X - gamma * X2).T @ X")),
    ("lstd", "b built from the next features", _lstd(b="X2.T @ r + 1e-3 * X.T @ r")),
    ("lstd", "gamma forgotten", _lstd(A="X.T @ (X - X2)")),
    ("lstd", "~done without converting: 0/1 integer flags become -1/-2",
     _lstd(next_rows="X2 * (~np.asarray(done))[:, None]")),
    ("lstd", "least-squares regression of r on X (no bootstrapping)", _lstd(A="X.T @ X")),
    # -- lsq_q_iteration --------------------------------------------------------------------
    ("lsq_q_iteration", "the RL 101 deck's argmax: a step that increases the squared error",
     _lsqi(fit="theta[b] + 0.5 * X[rows].T @ (X[rows] @ theta[b] - target[rows]) "
               "/ rows.sum()")),
    ("lsq_q_iteration", "mean over the next actions instead of the max",
     _lsqi(q_next="(X2 @ theta.T).mean(axis=1)")),
    ("lsq_q_iteration", "LSQ-iteration bootstraps through a terminal state (done ignored)",
     _lsqi(target="r + gamma * q_next")),
    ("lsq_q_iteration", "next value of the same action (no max)",
     _lsqi(q_next="np.einsum('nd,nd->n', X2, theta[a])")),
    ("lsq_q_iteration", "one iteration too few", _lsqi(loop="range(n_iter - 1)")),
    ("lsq_q_iteration", "one regression for all actions (theta shared)",
     _lsqi(fit="np.linalg.lstsq(X, target, rcond=None)[0]")),
    ("lsq_q_iteration", "no bootstrapping: every iteration regresses r alone",
     _lsqi(target="r + 0.0 * q_next")),
    # -- project ----------------------------------------------------------------------------
    ("project", "unweighted projection (mu ignored)",
     _project("    return Phi @ np.linalg.lstsq(Phi, v, rcond=None)[0]\n")),
    ("project", "returns the weights w*, not the values Phi w*",
     _project("    M = Phi.T * mu\n    return np.linalg.solve(M @ Phi, M @ v)\n")),
    ("project", "D on one side only: (Phi^T Phi)^-1 Phi^T D v",
     _project("    return Phi @ np.linalg.solve(Phi.T @ Phi, (Phi.T * mu) @ v)\n")),
    ("project", "sqrt(mu) weights squared twice (mu^2)",
     _project("    M = Phi.T * mu ** 2\n    return Phi @ np.linalg.solve(M @ Phi, M @ v)\n")),
    # -- answer_triad -----------------------------------------------------------------------
    ("answer_triad", "a smaller step size", 'answer_triad = "a"\n'),
    ("answer_triad", "more features", 'answer_triad = "c"\n'),
    ("answer_triad", "more steps", 'answer_triad = "d"\n'),
]

DELEGATE = {
    "tile_coder": '''import rl101.fa
def tile_coder(points, low, high, n_tiles, n_tilings):
    return rl101.fa.TileCoder(low, high, n_tiles, n_tilings).active(np.atleast_2d(points))
''',
    "semi_gradient_td0_update": '''from rl101.fa import semi_gradient_td0_update as _ref
def semi_gradient_td0_update(w, x, r, x2, done, alpha, gamma):
    return _ref(w, x, r, x2, done, alpha=alpha, gamma=gamma)
''',
    "lstd": '''import rl101.fa
def lstd(X, r, X2, done, gamma):
    N = len(r)
    batch = rl101.fa.Transitions(np.arange(N), np.zeros(N, int), np.asarray(r, float),
                                 np.arange(N, 2 * N), np.asarray(done, bool),
                                 np.asarray(done, bool))
    return rl101.fa.lstd(batch, np.vstack([X, X2]), gamma=gamma)
''',
    "lsq_q_iteration": '''import rl101.fa
def lsq_q_iteration(X, a, r, X2, done, n_actions, gamma, n_iter):
    N = len(r)
    batch = rl101.fa.Transitions(np.arange(N), np.asarray(a), np.asarray(r, float),
                                 np.arange(N, 2 * N), np.asarray(done, bool),
                                 np.asarray(done, bool))
    return rl101.fa.least_squares_q_iteration(batch, np.vstack([X, X2]), n_actions=n_actions,
                                              gamma=gamma, n_iter=n_iter).theta
''',
    "project": '''import rl101.fa
def project(v, Phi, mu):
    return rl101.fa.project(v, Phi, mu)
''',
}

#: (label of a WRONG entry, texts its feedback must show, texts it must not show): every
#: "likely mistake" hint of the visible tests fires for its mistake
FEEDBACK = [
    ("terminal next states keep their features (done ignored)",
     ["zero the rows of X2 where done"], []),
    ("A transposed: (X - gamma X2)^T X", ["A = X^T (X - gamma X2), not (X - gamma X2)^T X"], []),
    ("the SCOOL deck's sign: w - alpha delta x", ["gradient DEScent on the squared error"], []),
    ("the SCOOL deck's V(x_{t+1}): updated along x(s')", ["update along x(s), the state just left"],
     []),
    ("`done is True`: an np.bool_ or 0/1 flag bootstraps through the end",
     ["test it with `if done:`"], []),
    ("np.zeros_like(w): integer weights truncated", ["integer weights: compute in floats"], []),
    ("updates the caller's w in place (w += ...)", ["the caller's w after the call"], []),
    ("~done without converting: 0/1 integer flags become -1/-2", ["~ on 0/1 integers"], []),
    ("all tilings share one block of indices",
     ["tiling t gets its own block of m**K indices (m = n_tiles + 1)"], []),
    ("offsets subtracted instead of added",
     ["the offset is added, floor(u + o), and a tiling has m = n_tiles + 1 tiles"], []),
    ("tiles per dimension n instead of n + 1 (the upper edge spills over)",
     ["a tiling has m = n_tiles + 1 tiles per dimension (index t m**K + i)"], []),
    ("LSQ-iteration bootstraps through a terminal state (done ignored)",
     ["no bootstrapping through a terminal state: when done the target is r alone"], []),
    ("no bootstrapping: every iteration regresses r alone",
     ["the target bootstraps: r + gamma max_a' Q_n(s', a'), not r alone"], []),
    ("unweighted projection (mu ignored)",
     ["weight the squared errors by mu: here the plain mean (3) ignores mu"], []),
]

#: correct answers written differently from the solution: full marks, no flag
CORRECT = [
    ("semi_gradient_td0_update", "loops over the features, float(done) mask",
     '''def semi_gradient_td0_update(w, x, r, x2, done, alpha, gamma):
    w = [float(v) for v in w]
    x, x2 = [float(v) for v in x], [float(v) for v in x2]
    v_s = sum(wi * xi for wi, xi in zip(w, x))
    v_next = sum(wi * xi for wi, xi in zip(w, x2))
    delta = float(r) + gamma * (1.0 - float(bool(done))) * v_next - v_s
    return np.array([wi + alpha * delta * xi for wi, xi in zip(w, x)])
'''),
    ("lstd", "sums of outer products, np.where on the flags",
     '''def lstd(X, r, X2, done, gamma):
    X, X2, r = np.array(X, dtype=float), np.array(X2, dtype=float), np.array(r, dtype=float)
    keep = np.where(np.asarray(done).astype(bool), 0.0, 1.0)
    A = np.zeros((X.shape[1], X.shape[1]))
    b = np.zeros(X.shape[1])
    for x, ri, x2, k in zip(X, r, X2, keep):
        A += np.outer(x, x - gamma * k * x2)
        b += ri * x
    return np.linalg.lstsq(A, b, rcond=None)[0]
'''),
]
