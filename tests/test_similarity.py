"""``rl101 similarity`` (rl101/instructor/similarity.py): copies of rl101 and between students.

Submissions are built as notebooks in ``tmp_path`` from the real source notebooks, with the
solution region replaced; no nbgrader run. For every chapter: rl101's reference pasted into
the solution cell, renamed and reformatted, is flagged; two students sharing a solution with
cosmetic edits (renames, comments, reordered independent lines) are flagged as a pair; the
course's own solutions, the banks' correct alternatives and answers written here in other
styles are not flagged against rl101 or each other; the release stub never is.
"""

from __future__ import annotations

import ast
import importlib
import json
import shutil

import pytest
from conftest import ROOT, strip_markers

from rl101.instructor import similarity as S
from rl101.instructor.chapters import CHAPTERS, by_slug

SETTINGS = S.Settings()


# -- building submissions ----------------------------------------------------------------------
class _Rename(ast.NodeTransformer):
    """Rename every local name and argument (not builtins, module aliases, module names)."""

    def __init__(self, keep, prefix="zz"):
        self.keep, self.prefix, self.map = set(keep) | S.KEPT_NAMES, prefix, {}

    def new(self, name):
        if name in self.keep:
            return name
        return self.map.setdefault(name, f"{self.prefix}{len(self.map)}")

    def visit_Name(self, node):
        node.id = self.new(node.id)
        return node

    def visit_arg(self, node):
        node.arg = self.new(node.arg)
        return node


def _independent(a: ast.stmt, b: ast.stmt) -> bool:
    """Can the simple statements ``a`` and ``b`` swap places (no name of one in the other)?"""
    simple = (ast.Assign, ast.AugAssign, ast.AnnAssign, ast.Expr)
    if not (isinstance(a, simple) and isinstance(b, simple)):
        return False
    na = {n.id for n in ast.walk(a) if isinstance(n, ast.Name)}
    nb = {n.id for n in ast.walk(b) if isinstance(n, ast.Name)} - S.KEPT_NAMES
    calls = any(isinstance(n, ast.Call)
                and not (isinstance(n.func, ast.Attribute) and isinstance(n.func.value, ast.Name)
                         and n.func.value.id == "np")
                for s in (a, b) for n in ast.walk(s))
    return not calls and not (na & nb)


def reorder(tree: ast.AST) -> int:
    """Swap every pair of adjacent independent statements in ``tree``; how many swaps."""
    swaps = 0
    for node in ast.walk(tree):
        body = getattr(node, "body", None)
        if not isinstance(body, list):
            continue
        i = 0
        while i + 1 < len(body):
            if _independent(body[i], body[i + 1]):
                body[i], body[i + 1] = body[i + 1], body[i]
                swaps += 1
                i += 2
            else:
                i += 1
    return swaps


def disguise(code: str, *, prefix: str, keep=(), comment: str = "", shuffle: bool = False) -> str:
    """``code`` renamed (names -> prefix0, prefix1...), reformatted by ``ast.unparse``, comments
    added, docstrings dropped and, with ``shuffle``, independent statements swapped."""
    tree = ast.parse(code)
    _Rename(keep, prefix).visit(tree)
    if shuffle:
        reorder(tree)
    lines = ast.unparse(tree).splitlines()
    if comment:
        lines = [ln + f"  # {comment} {i}" if ln.strip() and not ln.rstrip().endswith(":")
                 else ln for i, ln in enumerate(lines)]
    return "\n".join(lines)


def _body(node: ast.FunctionDef) -> list[ast.stmt]:
    body = node.body
    if body and isinstance(body[0], ast.Expr) and isinstance(body[0].value, ast.Constant):
        body = body[1:]
    return body


def pasted_reference(ref: S.Reference, unit: str, *, fixed=()) -> str:
    """rl101's ``unit`` as a copier pastes it: the body (its own arguments' names changed,
    every local renamed, reformatted), or the whole class for a class."""
    module, _, name = unit.rpartition(".")
    node = ref.defs[module][name]
    keep = set(ref.defs[module]) | set(ref.imports[module]) | set(fixed)
    renamer = _Rename(keep, "v")
    if isinstance(node, ast.ClassDef):
        return ast.unparse(renamer.visit(node))
    return "\n".join(ast.unparse(renamer.visit(s)) for s in _body(node))


def fill(source_cell: str, body: str) -> str:
    """The source cell with its solution region(s) replaced by ``body`` (indented to the
    marker) and the markers dropped: a student's cell."""
    out, skip = [], False
    for ln in source_cell.splitlines():
        if S.SOLUTION_BEGIN in ln:
            indent = ln[: len(ln) - len(ln.lstrip())]
            out += [indent + b if b.strip() else b for b in body.splitlines()]
            skip = True
        elif S.SOLUTION_END in ln:
            skip = False
        elif not skip:
            out.append(ln)
    return "\n".join(out)


def source_cells(slug: str) -> dict[str, str]:
    return S.solution_cells(S.read_cells(ROOT / by_slug(slug).notebook))


def signature_arguments(cell: str) -> set[str]:
    """The argument names of the functions that the release cell defines (a paster keeps the
    release's signature and so its argument names)."""
    try:
        tree = ast.parse(S.strip_solution(cell))
    except SyntaxError:
        return set()
    return {a.arg for n in ast.walk(tree) if isinstance(n, ast.arguments)
            for a in n.args + n.kwonlyargs + n.posonlyargs}


def write_course(tmp_path, slug: str, submissions: dict[str, dict[str, str]]):
    """A course under ``tmp_path``: the chapter's source notebook and one submission per
    student (every solution cell the release stub unless given)."""
    chapter = by_slug(slug)
    src = ROOT / chapter.notebook
    dest = tmp_path / "course" / "source" / slug
    dest.mkdir(parents=True, exist_ok=True)
    shutil.copy2(src, dest / src.name)
    nb = json.loads(src.read_text())
    for student, cells in submissions.items():
        mine = json.loads(json.dumps(nb))
        for c in mine["cells"]:
            src_text = "".join(c["source"])
            gid = c["metadata"].get("nbgrader", {}).get("grade_id")
            if c["metadata"].get("nbgrader", {}).get("solution"):
                c["source"] = cells.get(gid, S.strip_solution(src_text))
            else:
                c["source"] = S.strip_solution(src_text)
        folder = tmp_path / "course" / "submitted" / student / slug
        folder.mkdir(parents=True, exist_ok=True)
        (folder / f"{slug}.ipynb").write_text(json.dumps(mine))
    return tmp_path


def _reference(slug: str) -> S.Reference:
    return S.Reference(by_slug(slug).modules, k=SETTINGS.k, window=SETTINGS.window)


def mapped(slug: str, ref: S.Reference) -> dict[str, str]:
    """grade_id -> the rl101 unit that its exercise corresponds to (first candidate)."""
    out = {}
    for gid, text in source_cells(slug).items():
        cands = ref.candidates(S.defined_names(text))
        if cands:
            out[gid] = cands[0]
    return out


# -- normalising and fingerprinting -----------------------------------------------------------
CODE = '''def f(Q, s, a, r, s2, done, alpha, gamma):
    """One Q-learning step."""
    Q = np.array(Q, dtype=float)            # a copy
    target = r if done else r + gamma * Q[s2].max()
    Q[s, a] += alpha * (target - Q[s, a])
    n = len(Q) + 3
    return Q, n
'''


def test_renaming_reformatting_and_comments_change_no_fingerprint():
    other = '''def update(table, x, u, reward, x_next, end, lr, disc):
    # no docstring, other names, other layout
    table = np.array(
        table, dtype=float)
    goal = reward if end \\
        else reward + disc*table[x_next].max()   # the target
    table[x, u] += lr*(goal - table[x, u])
    count = len(table) + 7
    return table, count
'''
    a, b = S.fingerprint(CODE), S.fingerprint(other)
    assert a.hashes == b.hashes and len(a.hashes) > 5


def test_reordering_independent_statements_changes_no_fingerprint():
    swapped = CODE.replace("    target = r if done else r + gamma * Q[s2].max()\n", "") \
        .replace("    return Q, n\n", "    target = r if done else r + gamma * Q[s2].max()\n"
                 "    return Q, n\n")
    assert S.fingerprint(CODE).hashes == S.fingerprint(swapped).hashes


def test_a_different_computation_has_other_fingerprints():
    other = CODE.replace("Q[s2].max()", "Q[s2, a2]").replace("+= alpha *", "= alpha *")
    a, b = S.fingerprint(CODE).hashes, S.fingerprint(other).hashes
    assert a != b and len(a & b) < len(a)


def test_winnowing_sees_every_long_enough_match():
    """Any shared run of ``k + window - 1`` tokens inside a statement gives a shared
    fingerprint (the winnowing guarantee), whatever surrounds it."""
    import numpy as np

    rng = np.random.default_rng(0)
    ops = ["+", "-", "*", "@", "/"]
    for _ in range(200):
        core = " ".join(f"{rng.choice(['x', '1', 'len(x)', 'x.max()'])} {rng.choice(ops)}"
                        for _ in range(5)) + " y"
        pre = " ".join(f"z{i} {rng.choice(ops)}" for i in range(rng.integers(0, 6)))
        post = " ".join(f"{rng.choice(ops)} 2" for _ in range(rng.integers(0, 6)))
        a = S.fingerprint(f"v = {pre} {core}\n", k=5, window=4)
        b = S.fingerprint(f"w = {core} {post}\n", k=5, window=4)
        assert a.hashes & b.hashes, (pre, core, post)


def test_code_that_does_not_tokenize_still_fingerprints():
    """A cell that does not tokenize (an unterminated string, an open bracket) keeps the
    fingerprints of every line that does."""
    tail = "    y = np.zeros(len(Q)) + Q.max()\n"
    broken = CODE + "    s = 'unterminated\n    x = (1, 2\n" + tail
    got = S.fingerprint(broken).hashes
    assert S.fingerprint(CODE).hashes <= got
    assert S.fingerprint(tail.strip() + "\n").hashes <= got
    assert S.fingerprint("%timeit f()\n!pip install x\n").hashes == set()


# -- every chapter: pasted rl101 is flagged, the course's answers are not -------------------------
def chapter_report(slug: str, tmp_path):
    """The report on one chapter's test class: ``paste`` (rl101 pasted into every exercise
    that corresponds to an rl101 function), ``pair_a``/``pair_b`` (the course solution,
    disguised twice), ``source`` (the course solution), ``correctN`` (the bank's correct
    alternatives, one student each), ``indepN`` (the answers written below), ``stub``."""
    ref = _reference(slug)
    sources = source_cells(slug)
    subs: dict[str, dict[str, str]] = {"source": {}, "pair_a": {}, "pair_b": {}, "paste": {},
                                       "stub": {}}
    for gid, cell in sources.items():
        subs["source"][gid] = strip_markers(cell)
        solution = strip_markers(cell)
        subs["pair_a"][gid] = disguise(solution, prefix="a", comment="mine")
        subs["pair_b"][gid] = disguise(solution, prefix="b", shuffle=True)
    for gid, unit in mapped(slug, ref).items():
        body = pasted_reference(ref, unit, fixed=signature_arguments(sources[gid]))
        cls = body.startswith("class ")
        subs["paste"][gid] = body if cls else fill(sources[gid], body)
    bank = importlib.import_module(by_chapter(slug).bank_module)
    for i, (gid, _label, src) in enumerate(getattr(bank, "CORRECT", [])):
        subs.setdefault(f"correct{i}", {})[gid] = src
    for i, (gid, src) in enumerate(INDEPENDENT.get(slug, [])):
        subs.setdefault(f"indep{i}", {})[gid] = src
    write_course(tmp_path, slug, subs)
    return S.run(slug, root=tmp_path, settings=SETTINGS), mapped(slug, ref)


def by_chapter(slug):
    return by_slug(slug)


def detection(report: S.Report, targets: dict[str, str]) -> tuple[int, int, list[str]]:
    flagged = {c.grade_id for c in report.flagged
               if c.student == "paste" and c.against_reference}
    return len(flagged & set(targets)), len(targets), sorted(set(targets) - flagged)


@pytest.mark.parametrize("chapter", CHAPTERS, ids=lambda c: c.slug)
def test_chapter(chapter, tmp_path):
    report, targets = chapter_report(chapter.slug, tmp_path)
    assert report.problems == []
    flagged = report.flagged
    # rl101 pasted, renamed and reformatted: flagged, naming the function, wherever the
    # exercise's own code is long enough to judge
    found, total, missed = detection(report, targets)
    assert found >= 1, f"{chapter.slug}: no pasted rl101 function flagged (missed {missed})"
    for c in report.cases:
        if c.student == "paste" and c.against_reference and c.grade_id in targets:
            assert c.other == f"rl101 {targets[c.grade_id]}"
            if c.score >= SETTINGS.threshold_reference and c.tokens >= 2 * SETTINGS.min_tokens:
                assert c.flagged
    long_pastes = [c for c in report.cases if c.student == "paste" and c.against_reference
                   and c.grade_id in targets and c.tokens >= 2 * SETTINGS.min_tokens]
    assert all(c.flagged for c in long_pastes), [(c.grade_id, c.score) for c in long_pastes]
    # two students sharing a solution with cosmetic edits: flagged as a pair, for every
    # exercise long enough to judge
    pairs = {c.grade_id for c in flagged if {c.student, c.other} == {"pair_a", "pair_b"}}
    assert pairs, f"{chapter.slug}: the disguised shared solution is not flagged as a pair"
    for c in report.cases:
        if {c.student, c.other} == {"pair_a", "pair_b"} and c.tokens >= 2 * SETTINGS.min_tokens:
            assert c.flagged, (c.grade_id, c.score)
    # independent answers: never flagged against rl101, nor against each other (the course's
    # solution, the bank's alternatives and the answers below; the pair students are the
    # course's solution disguised, and the bank's alternatives are edits of the course's own
    # solution, so those pairs are not independent and not asserted)
    wrong = [(c.student, c.grade_id, c.other, round(c.score, 2)) for c in flagged
             if c.against_reference
             and (c.student in ("source", "stub") or c.student.startswith(("correct", "indep")))]
    assert wrong == [], f"{chapter.slug}: independent answers flagged against rl101"
    wrong = [(c.student, c.other, c.grade_id) for c in flagged if not c.against_reference
             and ({c.student, c.other} & {"stub"}
                  or c.student.startswith("indep") or c.other.startswith("indep"))]
    assert wrong == [], f"{chapter.slug}: independent answers flagged as a pair"
    # the release stub is never flagged, and the HTML names every flagged case
    assert not [c for c in flagged if "stub" in (c.student, c.other)]
    page = (tmp_path / "course" / "similarity" / f"{chapter.slug}.html").read_text()
    assert all(c.grade_id in page for c in flagged)


# answers written here in other styles (loops where the course vectorises, and so on)
INDEPENDENT: dict[str, list[tuple[str, str]]] = {
    "02-policy-evaluation": [
        ("policy_evaluation_linear", '''\
def policy_evaluation_linear(P, R, gamma, policy, terminal=None):
    P = np.asarray(P, float); R = np.asarray(R, float); pol = np.asarray(policy, float)
    S = P.shape[0]
    A = np.zeros((S, S)); b = np.zeros(S)
    for x in range(S):
        if terminal is not None and terminal[x]:
            A[x, x] = 1.0
            continue
        for a in range(P.shape[1]):
            b[x] += pol[x, a] * np.dot(P[x, a], R[x, a])
            A[x] -= gamma * pol[x, a] * P[x, a]
        A[x, x] += 1.0
    return np.linalg.solve(A, b)
'''),
        ("policy_evaluation_iterative", '''\
def policy_evaluation_iterative(P, R, gamma, policy, eps=1e-6,
                                terminal=None):
    P = np.asarray(P, float); R = np.asarray(R, float); pol = np.asarray(policy, float)
    r = (pol * (P * R).sum(axis=2)).sum(axis=1)
    M = (pol[:, :, None] * P).sum(axis=1)
    mask = np.zeros(len(r), bool) if terminal is None else np.asarray(terminal, bool)
    tol = np.inf if gamma == 0 else (eps if gamma == 1 else eps * (1 - gamma) / (2 * gamma))
    V, k = np.zeros(len(r)), 0
    while True:
        k += 1
        W = np.where(mask, 0.0, r + gamma * M.dot(V))
        if np.abs(W - V).max() < tol:
            return W, k
        V = W
'''),
    ],
    "03-policy-iteration": [
        ("value_iteration", '''def value_iteration(P, R, gamma, eps=1e-6, terminal=None):
    P = np.asarray(P, float); R = np.asarray(R, float)
    nS, nA, _ = P.shape
    done = np.zeros(nS, bool) if terminal is None else np.asarray(terminal, bool)
    expected = np.einsum("ijk,ijk->ij", P, R)
    values = np.zeros(nS)
    sweeps = 0
    stop = eps * (1 - gamma) / (2 * gamma) if 0 < gamma < 1 else eps
    while True:
        sweeps += 1
        q = expected + gamma * np.tensordot(P, values, axes=([2], [0]))
        new = np.where(done, 0.0, q.max(axis=1))
        change = np.max(np.abs(new - values))
        values = new
        if change < stop or gamma == 0:
            break
    q = expected + gamma * np.tensordot(P, values, axes=([2], [0]))
    return values, q.argmax(axis=1), sweeps
'''),
    ],
    "05-q-learning-sarsa": [
        ("q_learning", '''def q_learning(env, n_episodes, gamma, alpha, epsilon, rng):
    table = np.zeros((env.observation_space.n, env.action_space.n))
    first = True
    for _ in range(n_episodes):
        state, info = env.reset(seed=int(rng.integers(2**31))) if first else env.reset()
        first = False
        finished = False
        while not finished:
            row = table[state]
            if rng.random() < epsilon:
                action = int(rng.integers(len(row)))
            else:
                best = np.nonzero(row == np.max(row))[0]
                action = int(rng.choice(best))
            nxt, reward, term, trunc, info = env.step(action)
            boot = 0.0 if term else gamma * np.max(table[nxt])
            table[state, action] = (1 - alpha) * table[state, action] + alpha * (reward + boot)
            state = nxt
            finished = term or trunc
    return table
'''),
    ],
    "10-actor-critic": [
        ("gae", '''def gae(rewards, values, next_values, terminated, gamma, lam):
    r = np.asarray(rewards, float)
    out = np.zeros_like(r)
    running = 0.0
    for t in reversed(range(len(r))):
        live = 1.0 - float(terminated[t])
        delta = r[t] + gamma * live * next_values[t] - values[t]
        running = delta + gamma * lam * live * running
        out[t] = running
    return out
'''),
    ],
}


# -- robustness, output, configuration ---------------------------------------------------------
def test_malformed_notebook_is_reported_and_skipped(tmp_path):
    slug = "05-q-learning-sarsa"
    sol = strip_markers(source_cells(slug)["q_learning"])
    write_course(tmp_path, slug, {"ann": {"q_learning": sol},
                                  "bob": {"q_learning": disguise(sol, prefix="q")}})
    bad = tmp_path / "course" / "submitted" / "eve" / slug
    bad.mkdir(parents=True)
    (bad / f"{slug}.ipynb").write_text('{"cells": [')
    worse = tmp_path / "course" / "submitted" / "mal" / slug
    worse.mkdir(parents=True)
    (worse / f"{slug}.ipynb").write_text('{"cells": [{"source": 3, "metadata": {"nbgrader": '
                                         '{"solution": true, "grade_id": "q_learning"}}, '
                                         '"cell_type": "code"}]}')
    report = S.run(slug, root=tmp_path)
    assert any("eve" in p and "not valid JSON" in p and "skipped" in p for p in report.problems)
    assert any("mal" in p and "neither text" in p for p in report.problems)
    assert any({c.student, c.other} == {"ann", "bob"} for c in report.flagged)


def test_student_text_is_escaped_in_the_html_and_terminal(tmp_path):
    slug = "05-q-learning-sarsa"
    sol = strip_markers(source_cells(slug)["q_learning"])
    evil = sol + "\n    x = '</pre><script>alert(1)</script>'\n"
    name = "<img src=x onerror=alert(2)>"
    write_course(tmp_path, slug, {name: {"q_learning": evil},
                                  "bob\x1b[2J": {"q_learning": disguise(sol, prefix="q")}})
    report = S.run(slug, root=tmp_path)
    page = (tmp_path / "course" / "similarity" / f"{slug}.html").read_text()
    assert "<script>alert(1)" not in page and "&lt;script&gt;alert(1)" in page
    assert "<img src=x" not in page and "&lt;img src=x onerror=alert(2)&gt;" in page
    assert report.lines() and all("\x1b" not in ln for ln in report.lines())


def test_settings_file(tmp_path):
    (tmp_path / "course").mkdir()
    assert S.load_settings(tmp_path) == S.Settings()
    shutil.copy2(ROOT / "course" / "similarity.toml", tmp_path / "course" / "similarity.toml")
    assert S.load_settings(tmp_path) == S.Settings()  # the shipped file holds the defaults
    path = tmp_path / "course" / "similarity.toml"
    path.write_text("[similarity]\nthreshold_pair = 0.5\nmin_tokens = 10\n")
    assert S.load_settings(tmp_path) == S.Settings(threshold_pair=0.5, min_tokens=10)
    for text, match in [("[similarity]\nthreshold = 0.5\n", "unknown setting.*threshold"),
                        ("[similarity]\nthreshold_pair = 1.5\n", r"in \(0, 1\]"),
                        ("[similarity]\nmin_tokens = 'many'\n", "must be an integer"),
                        ("[similarity\n", "not valid TOML")]:
        path.write_text(text)
        with pytest.raises(ValueError, match=match):
            S.load_settings(tmp_path)


def test_thresholds_decide_what_is_flagged(tmp_path):
    slug = "05-q-learning-sarsa"
    sol = strip_markers(source_cells(slug)["q_learning"])
    write_course(tmp_path, slug, {"ann": {"q_learning": sol},
                                  "bob": {"q_learning": disguise(sol, prefix="q")}})
    assert S.run(slug, root=tmp_path).flagged
    assert not S.run(slug, root=tmp_path, settings=S.Settings(min_tokens=10_000)).flagged


def test_grade_summary_section_never_fails(tmp_path, capsys):
    from rl101.instructor.grader import similarity_summary

    text = similarity_summary("99-nothing", root=tmp_path)
    assert text.strip().startswith("similarity: not computed") and "99-nothing" in text
    slug = "05-q-learning-sarsa"
    sol = strip_markers(source_cells(slug)["q_learning"])
    write_course(tmp_path, slug, {"ann": {"q_learning": sol},
                                  "bob": {"q_learning": disguise(sol, prefix="q")}})
    text = similarity_summary(slug, root=tmp_path)
    assert "ann" in text and "bob" in text and "q_learning" in text
    assert f"course/similarity/{slug}.html" in text


def test_cli_prints_one_line_per_flagged_case(tmp_path, capsys):
    slug = "05-q-learning-sarsa"
    sol = strip_markers(source_cells(slug)["q_learning"])
    write_course(tmp_path, slug, {"ann": {"q_learning": sol},
                                  "bob": {"q_learning": disguise(sol, prefix="q")},
                                  "cat": {}})
    assert S.report_command(slug, root=tmp_path) == 0
    out = capsys.readouterr().out.splitlines()
    flagged = [ln for ln in out if ln.startswith("similarity")]
    assert len(flagged) == 1 and "ann" in flagged[0] and "bob" in flagged[0]
    assert "q_learning" in flagged[0] and "%" in flagged[0]
    assert not any("cat" in ln for ln in out)
