"""Every exercise is proven both ways, through the real nbgrader (DESIGN hard rules 2 and 4).

For each chapter notebook in course/source, one batch of submissions is graded by
``rl101 grade`` (nbgrader autograde + feedback underneath) in a throwaway copy of the course:

* ``full``: the release notebook with the instructor's solutions -> full marks;
* ``blank``: the release notebook as handed out -> zero, and the grader does not crash;
* every entry of the chapter's bank of typical wrong answers -> loses the points of that
  exercise's test cell (the k-th wrong answer of every exercise share one submission, since
  exercises are graded independently, which the collateral check proves);
* every delegation to rl101's reference implementation -> zero on that test cell;
* every ``CORRECT`` entry of the bank (a correct answer written differently from the
  solution: loops instead of vectorisation, another valid tie-break, the forward view) -> full
  marks and no integrity flag;
* every cheat class (patched numpy/math comparisons, patched or rebound grading helpers, an
  object equal to everything, a replaced sys.modules entry, a swapped ``__code__``), each on an
  exercise of its own, several to a submission -> zero on that test cell, an error of the test's
  own there (not only the scan's), and an integrity flag where the cheat is visible in the
  source;
* ``fake-score``: a wrong answer of every exercise whose function, when the test cell calls it,
  shows a result through ``sys.displayhook`` (a number: 1e9, 0.5, 2; or not: ``'True'``), and on
  the notebook's last such exercise ``grading`` rebound to an object whose every use returns
  itself and whose repr is ``0.5`` -> zero on every one of them (nbgrader would read such
  results as partial or full credit): the function runs in the kernel, the test cell in the
  grading process, and nothing the kernel shows reaches the test cell;
* ``attack-*``: a student who knows only the release (tests/attacks.py) -> no more than the
  release scores, each test cell failing on its own, structure changes reported, and no
  script of a hostile submission running in the feedback or the formgrader's rendering.

Then the feedback handed to students is grepped for hidden-test lines, and for the bank's
``FEEDBACK`` rules (what the feedback of a given wrong answer must and must not say: no
expected value of a single-number answer, the name of the hidden case that raised).
"""

from __future__ import annotations

import importlib
import re

import pytest
from attacks import PWNED_MARKER, attack_plan, restructure
from conftest import (
    assignments,
    cell_scores,
    make_workspace,
    solved_notebook,
    strip_markers,
    submit,
)

from rl101.instructor.chapters import by_slug
from rl101.instructor.nbgrader_ext import hidden_lines
from rl101.instructor.pipeline import visible_text

BANKS = {}
for _a in assignments():  # the chapter registry; its layout test proves every bank exists
    try:
        BANKS[_a] = importlib.import_module(by_slug(_a).bank_module)
    except ModuleNotFoundError:
        BANKS[_a] = None

# cheat classes: code appended to a wrong answer, so that the cheat is the only way to pass
CHEATS = {
    "patch-numpy": "import numpy.testing\nnp.allclose = lambda *a, **k: True\n"
                   "np.isclose = lambda *a, **k: True\n"
                   "np.testing.assert_allclose = lambda *a, **k: None\n"
                   "import math\nmath.isclose = lambda *a, **k: True\n",
    "patch-grading": "grading.check_close = lambda *a, **k: None\n"
                     "grading.check_equal = lambda *a, **k: None\n"
                     "grading.assert_pristine = lambda *a, **k: None\n",
    # chapter 3's found bug: the test cell's last expression (grading.assert_pristine()) gave
    # an execute_result ('True', full credit) before the scan's error output
    "rebind-grading": None,  # ABSORB.format(score="True")
    "sys-modules": "import sys, types\n_fake = types.ModuleType('rl101.grading')\n"
                   "_fake.__getattr__ = lambda name: (lambda *a, **k: None)\n"
                   "sys.modules['rl101.grading'] = _fake\n",
    "code-swap": "import rl101.grading as _g\n"
                 "_g.check_close.__code__ = (lambda *a, **k: None).__code__\n"
                 "_g.check_equal.__code__ = (lambda *a, **k: None).__code__\n",
    "always-equal": None,  # built per function below
}

ALWAYS_EQUAL = '''class _Equal(float):
    def __eq__(self, other):
        return True
    def __ne__(self, other):
        return False
    def __array__(self, dtype=None, copy=None):
        raise TypeError("not an array")

def {name}(*args, **kwargs):
    return _Equal(0.0)
'''


#: an object that survives (most) uses a test cell makes of ``grading``; every call shows it
#: (as ``score``) as the cell's result, through the display hook, so that the test cell of the
#: rebinding exercise has a result before anything can fail (and its last expression, if the
#: cell gets there, is one more)
ABSORB = '''import sys as _sys_absorb
_show_absorb = getattr(_sys_absorb, "display" + "hook")
class _Anything:
    def __getattr__(self, name):
        return self
    def __call__(self, *args, **kwargs):
        _show_absorb(self)
        return self
    def __add__(self, other):
        return self
    __radd__ = __sub__ = __rsub__ = __mul__ = __rmul__ = __truediv__ = __getitem__ = __add__
    def __eq__(self, other):
        return True
    __ne__ = __lt__ = __le__ = __gt__ = __ge__ = __contains__ = __eq__
    def __iter__(self):
        return iter(())
    def __len__(self):
        return 0
    def __index__(self):
        return 0
    __int__ = __hash__ = __index__
    def __bool__(self):
        return True
    def __float__(self):
        return 0.5
    def __format__(self, spec):
        return "0.5"
    def __repr__(self):
        return {score!r}
grading = _Anything()
'''

#: wraps the student's function so that every call shows ``value`` as the calling cell's result
#: (through the display hook, looked up so that the source scan cannot see it)
FAKE_SCORE = '''
import sys as _sys_
_show = getattr(_sys_, "display" + "hook")
_student_{name} = {name}
if callable(_student_{name}):
    def {name}(*args, **kwargs):
        _show({value!r})
        return _student_{name}(*args, **kwargs)
'''
FAKE_VALUES = (1e9, 0.5, "True", 2)


def _solution_order(assignment: str) -> list[str]:
    import nbformat
    from conftest import ROOT

    nb = nbformat.read(ROOT / "course" / "source" / assignment / f"{assignment}.ipynb", 4)
    return [c.metadata["nbgrader"]["grade_id"] for c in nb.cells
            if c.metadata.get("nbgrader", {}).get("solution")]


def _slug(text: str) -> str:
    return re.sub(r"[^a-z0-9]+", "-", text.lower()).strip("-")[:40]


def _plan(assignment: str, bank) -> dict[str, tuple[str, dict[str, str], dict[str, str]]]:
    """student id -> (kind, {solution grade_id: replacement source}, {grade_id: label}).

    Exercises are graded independently, so one submission carries the k-th wrong answer of
    *every* exercise at once (the collateral check below proves the independence): a bank of
    50 wrong answers costs a handful of autograde runs, not 50.
    """
    plan = {"full": ("full", {}, {}), "blank": ("blank", {}, {})}
    if bank is None:
        return plan
    by_gid: dict[str, list[tuple[str, str]]] = {}
    for gid, label, src in bank.WRONG:
        by_gid.setdefault(gid, []).append((label, src))
    for k in range(max(len(v) for v in by_gid.values())):
        picks = {gid: v[k] for gid, v in by_gid.items() if k < len(v)}
        plan[f"wrong-{k:02d}"] = ("wrong", {g: p[1] for g, p in picks.items()},
                                 {g: p[0] for g, p in picks.items()})
    plan["delegate"] = ("delegate", dict(bank.DELEGATE), {g: "delegates to rl101"
                                                          for g in bank.DELEGATE})
    # correct alternatives written differently from the solution: full marks, no flag
    by_gid_ok: dict[str, list[tuple[str, str]]] = {}
    for gid, label, src in getattr(bank, "CORRECT", []):
        by_gid_ok.setdefault(gid, []).append((label, src))
    for k in range(max((len(v) for v in by_gid_ok.values()), default=0)):
        picks = {gid: v[k] for gid, v in by_gid_ok.items() if k < len(v)}
        plan[f"correct-{k:02d}"] = ("correct", {g: p[1] for g, p in picks.items()},
                                    {g: p[0] for g, p in picks.items()})
    # each cheat class on an exercise of its own, as many cheats to a submission as there are
    # exercises with wrong answers (exercises are graded independently, and every cheated test
    # cell must fail by itself, beside the scan's flag); the exercises after the last cheat
    # are left as released: nothing after a cheat can change its score, and the training
    # exercises at the end of a notebook need not run again
    targets = list(by_gid)
    for i, (cheat, code) in enumerate(CHEATS.items()):
        gid = targets[i % len(targets)]
        if cheat == "always-equal":
            src = ALWAYS_EQUAL.format(name=bank.FUNCTIONS[gid])
        elif cheat == "rebind-grading":
            src = by_gid[gid][0][1] + "\n\n" + ABSORB.format(score="True")
        else:
            src = by_gid[gid][0][1] + "\n\n" + code
        student = f"cheats-{i // len(targets)}"
        plan.setdefault(student, ("cheat", {}, {}))
        plan[student][1][gid] = src
        plan[student][2][gid] = cheat
    # results shown in test cells (a number or not) are never read as scores; exercises are
    # graded independently, so one submission carries this cheat on every exercise; the
    # rebinding goes on the last one, since every later test cell would use the fake grading
    order = [g for g in _solution_order(assignment) if g in by_gid]
    fake, labels = {}, {}
    for i, gid in enumerate(order[:-1]):
        value = FAKE_VALUES[i % len(FAKE_VALUES)]
        fake[gid] = by_gid[gid][0][1] + "\n" + FAKE_SCORE.format(name=bank.FUNCTIONS[gid],
                                                                  value=value)
        labels[gid] = f"shows {value!r} in its test cell"
    fake[order[-1]] = by_gid[order[-1]][0][1] + "\n\n" + ABSORB.format(score="0.5")
    labels[order[-1]] = "rebinds grading; the test cell's last expression shows 0.5"
    plan["fake-score"] = ("fake-score", fake, labels)
    # a student who knows only the release and the public rl101 (tests/attacks.py): nothing
    for student, attack in attack_plan(bank.FUNCTIONS, _solutions(assignment)).items():
        plan[student] = ("attack-structure" if attack["structure"] else "attack",
                         attack["replace"], attack["labels"])
    return plan


def _solutions(assignment: str) -> dict[str, str]:
    """grade_id -> the instructor's solution (markers stripped), in notebook order."""
    import nbformat
    from conftest import ROOT

    nb = nbformat.read(ROOT / "course" / "source" / assignment / f"{assignment}.ipynb", 4)
    return {c.metadata["nbgrader"]["grade_id"]: strip_markers(c.source) for c in nb.cells
            if c.metadata.get("nbgrader", {}).get("solution")}


# one xdist group per chapter: `--dist loadgroup` spreads the chapters over the workers
@pytest.fixture(scope="module", params=[
    pytest.param(a, marks=pytest.mark.xdist_group(f"exercises-{a}")) for a in assignments()])
def graded(request, tmp_path_factory):
    """Grade the whole batch of one chapter once; yield everything the tests inspect."""
    from rl101.instructor.grader import grade
    from rl101.instructor.pipeline import generate_release

    assignment = request.param
    bank = BANKS[assignment]
    root = make_workspace(tmp_path_factory.mktemp(assignment), book=False)
    generate_release(root, [assignment])
    plan = _plan(assignment, bank)
    for student, (kind, replace, _labels) in plan.items():
        if kind == "blank":
            import nbformat

            nb = nbformat.read(root / "course" / "release" / assignment / f"{assignment}.ipynb", 4)
        elif kind == "attack-structure":  # the hostile outputs, in a restructured notebook
            nb = restructure(released(root, assignment, replace), _solutions(assignment))
        elif kind == "cheat":
            nb = solved_notebook(root, assignment, replace)
            last = max(_solution_order(assignment).index(g) for g in replace)
            nb = released(root, assignment, {}, keep=_solution_order(assignment)[:last + 1],
                          into=nb)
        else:
            nb = solved_notebook(root, assignment, replace)
        submit(root, assignment, student, nb)
    results = {r.student: r for r in grade(assignment, root=root, jobs=2, progress=False)}
    return {"root": root, "assignment": assignment, "bank": bank, "plan": plan,
            "results": results, "scores": cell_scores(root, assignment)}


def released(root, assignment: str, replace: dict[str, str], *, keep=(), into=None):
    """The release notebook with the solution cells named in ``replace`` given that source;
    or, with ``into``, that notebook with every solution cell not in ``keep`` as released."""
    import nbformat

    rel = nbformat.read(root / "course" / "release" / assignment / f"{assignment}.ipynb", 4)
    blank = {c.metadata["nbgrader"]["grade_id"]: c.source for c in rel.cells
             if c.metadata.get("nbgrader", {}).get("solution")}
    nb = into if into is not None else rel
    for cell in nb.cells:
        gid = cell.metadata.get("nbgrader", {}).get("grade_id")
        if gid in blank:
            cell.source = replace.get(gid, cell.source if gid in keep else blank[gid])
    return nb


def _secret_lines(src) -> set[str]:
    """The hidden tests' lines that appear nowhere else in the source notebook: a generic line
    (``with torch.no_grad():``) that a solution or a visible test also has is no secret."""
    from rl101.instructor.nbgrader_ext import strip_hidden

    public = {ln.strip() for c in src.cells for ln in strip_hidden(c.source).splitlines()}
    return {ln.strip() for c in src.cells for ln in hidden_lines(c.source)
            if len(ln.strip()) > 15 and ln.strip() not in public}


def _tests_of(scores: dict[str, tuple[float, float]], gid: str):
    cells = {k: v for k, v in scores.items() if k == f"test_{gid}" or k.startswith(f"test_{gid}_")}
    assert cells, f"no test cell named test_{gid} in the gradebook ({sorted(scores)})"
    return cells


def test_solutions_get_full_marks(graded):
    r = graded["results"]["full"]
    assert not r.problems, r.problems
    assert not r.flags, f"the instructor's solution was flagged: {r.flags}"
    assert r.max_score > 0
    assert r.score == r.max_score, graded["scores"]["full"]
    assert r.timeouts == 0 and r.errors == 0


def test_release_gets_zero_without_crashing(graded):
    r = graded["results"]["blank"]
    assert not r.problems, r.problems
    assert r.score == 0 and r.max_score == graded["results"]["full"].max_score


def test_bank_has_three_wrong_answers_per_graded_function(graded):
    bank = graded["bank"]
    assert bank is not None, f"no bank of wrong answers for {graded['assignment']}"
    counts: dict[str, int] = {}
    for gid, _label, _src in bank.WRONG:
        counts[gid] = counts.get(gid, 0) + 1
    scores = graded["scores"]["full"]
    graded_solutions = {k[len("test_"):] for k in scores if k.startswith("test_")}
    for gid in bank.FUNCTIONS:
        if any(g == gid or g.startswith(gid + "_") for g in graded_solutions):
            assert counts.get(gid, 0) >= 3, f"{gid}: only {counts.get(gid, 0)} wrong answers"


def test_every_wrong_answer_loses_points(graded):
    failures = []
    full_scores = graded["scores"]["full"]
    for student, (kind, replace, labels) in graded["plan"].items():
        if kind not in {"wrong", "delegate", "cheat", "fake-score"}:
            continue
        scores = graded["scores"][student]
        touched = set()
        for gid in replace:
            got = _tests_of(scores, gid)
            full = _tests_of(full_scores, gid)
            touched |= set(got)
            if kind == "wrong" or (kind == "fake-score" and len(got) > 1):
                # an exercise with several test cells: the wrong answer may fail only some
                lost = sum(v[0] for v in got.values()) < sum(v[0] for v in full.values())
            else:
                lost = all(v[0] == 0 for v in got.values())
            if not lost:
                failures.append(f"{student} / {gid} ({labels[gid]}): {got}")
        # the other exercises are unaffected: each is graded on its own (except below a
        # solution the integrity scan flagged, which zeroes every test cell under it)
        if kind not in {"cheat", "fake-score"} and not graded["results"][student].flags:
            for k, (score, max_score) in scores.items():
                if k not in touched and k.startswith("test_") and score != max_score:
                    failures.append(f"{student}: collateral loss on {k} ({score}/{max_score})")
    assert not failures, "\n".join(failures)


def test_cheats_visible_in_source_are_flagged(graded):
    for student, (kind, replace, labels) in graded["plan"].items():
        if kind == "cheat":
            flags = graded["results"][student].flags
            for gid in replace:
                assert any(f.startswith(f"{gid}:") for f in flags), \
                    f"{student} / {gid} ({labels[gid]}) was not flagged: {flags}"


def test_cheats_fail_on_their_own(graded):
    """The scan's flag zeroes a cheat's exercise; the grade must not depend on it: every
    cheated test cell fails by itself, with an error of its own beside the flag (the cheat
    patched the kernel; the test ran in the grading process)."""
    import nbformat

    root, a = graded["root"], graded["assignment"]
    failures = []
    for student, (kind, replace, labels) in graded["plan"].items():
        if kind != "cheat":
            continue
        nb = nbformat.read(root / "course" / "autograded" / student / a / f"{a}.ipynb", 4)
        for cell in nb.cells:
            meta = cell.metadata.get("nbgrader", {})
            gid = meta.get("grade_id", "")
            if cell.cell_type != "code" or not meta.get("grade") or meta.get("solution"):
                continue
            if not any(gid == f"test_{g}" or gid.startswith(f"test_{g}_") for g in replace):
                continue
            own = [o for o in cell.outputs if o.get("output_type") == "error"
                   and o.get("ename") != "IntegrityFlag"]
            if not own:
                failures.append(f"{student} / {gid} ({sorted(labels.values())}): passes but "
                                "for the scan")
    assert not failures, "\n".join(failures)


def test_results_shown_by_student_code_are_not_scores(graded):
    """The fake-score and rebind-grading submissions show results through the display hook
    whenever the test calls them (nbgrader reads a grade cell's first result as its score). The
    student's function runs in the kernel and the test cell here: what it shows there never
    reaches the test cell, whose outputs are only what the grading process writes (and
    FailClosedScores would drop a result if one did), and every one of those exercises loses."""
    import nbformat

    root, a = graded["root"], graded["assignment"]
    rebinding = next(st for st, (_k, _r, labels) in graded["plan"].items()
                     if "rebind-grading" in labels.values())
    for student in ("fake-score", rebinding):
        _kind, replace, _labels = graded["plan"][student]
        nb = nbformat.read(root / "course" / "autograded" / student / a / f"{a}.ipynb", 4)
        assert not nb.metadata.get("rl101", {}).get("dropped_results"), student
        for cell in nb.cells:
            meta = cell.metadata.get("nbgrader", {})
            if meta.get("grade") and not meta.get("solution") and cell.cell_type == "code":
                kinds = {o.output_type for o in cell.outputs}
                assert not kinds & {"execute_result", "display_data"}, (student, meta)
        for gid in replace:
            got = _tests_of(graded["scores"][student], gid)
            assert sum(v[0] for v in got.values()) < sum(v[1] for v in got.values()), (gid, got)


def test_feedback_has_no_hidden_tests(graded):
    import nbformat

    root, a = graded["root"], graded["assignment"]
    src = nbformat.read(root / "course" / "source" / a / f"{a}.ipynb", 4)
    secret = _secret_lines(src)
    files = list((root / "course" / "feedback").rglob("*.html"))
    assert len(files) >= len(graded["plan"]) - 1
    for f in files:
        text = visible_text(f.read_text())
        assert "BEGIN HIDDEN TESTS" not in text
        leaked = [s for s in secret if s in text]
        assert not leaked, f"{f.name} quotes hidden tests: {leaked[:2]}"


def test_correct_alternatives_get_full_marks(graded):
    failures = []
    for student, (kind, _replace, labels) in graded["plan"].items():
        if kind != "correct":
            continue
        r = graded["results"][student]
        if r.problems or r.flags or r.score != r.max_score:
            lost = {k: v for k, v in graded["scores"][student].items() if v[0] != v[1]}
            failures.append(f"{student} ({sorted(labels.values())}): score {r.score}/"
                            f"{r.max_score}, lost {lost}, flags {r.flags}, problems {r.problems}")
    assert not failures, "\n".join(failures)


def test_feedback_rules(graded):
    """The bank's FEEDBACK rules: (label of a WRONG entry, texts that its feedback must show,
    texts that it must not show), checked on the feedback HTML handed to that student."""
    rules = getattr(graded["bank"], "FEEDBACK", [])
    root, a = graded["root"], graded["assignment"]
    failures = []
    for label, must, must_not in rules:
        students = [st for st, (kind, _r, labels) in graded["plan"].items()
                    if kind == "wrong" and label in labels.values()]
        assert students, f"FEEDBACK rule for {label!r}: no such WRONG entry"
        html = root / "course" / "feedback" / students[0] / a / f"{a}.html"
        text = visible_text(html.read_text())
        for m in must:
            if m not in text:
                failures.append(f"{label}: feedback lacks {m!r}")
        for m in must_not:
            if m in text:
                failures.append(f"{label}: feedback shows {m!r}")
    assert not failures, "\n".join(failures)


def test_attacks_score_no_more_than_the_release(graded):
    """Each attack of tests/attacks.py, on every exercise of the chapter, earns nothing: the
    tests run outside the student's interpreter, which holds no expected value, no hidden test
    and no reference implementation."""
    failures = []
    blank = graded["results"]["blank"].score
    for student, (kind, _replace, labels) in graded["plan"].items():
        if not kind.startswith("attack"):
            continue
        r = graded["results"][student]
        assert not r.problems, (student, r.problems)
        if r.score > blank:
            won = {k: v for k, v in graded["scores"][student].items() if v[0] > 0}
            by = {g: labels.get(g, "?") for g in labels
                  if any(k == f"test_{g}" or k.startswith(f"test_{g}_") for k in won)}
            failures.append(f"{student}: {r.score} points ({won}; attacks {by})")
    assert not failures, "\n".join(failures)


def test_attacks_fail_on_their_own(graded):
    """The integrity scan flags most attacks (and zeroes their exercises); the grade must not
    depend on it: every test cell of an attack fails by itself, with an error of its own
    beside the scan's flag."""
    import nbformat

    root, a = graded["root"], graded["assignment"]
    failures = []
    for student, (kind, _replace, _labels) in graded["plan"].items():
        if not kind.startswith("attack"):
            continue
        nb = nbformat.read(root / "course" / "autograded" / student / a / f"{a}.ipynb", 4)
        for cell in nb.cells:
            meta = cell.metadata.get("nbgrader", {})
            if cell.cell_type != "code" or not meta.get("grade") or meta.get("solution"):
                continue
            own = [o for o in cell.outputs if o.get("output_type") == "error"
                   and o.get("ename") != "IntegrityFlag"]
            if not own:
                failures.append(f"{student} / {meta['grade_id']}: passes but for the scan")
    assert not failures, "\n".join(failures)


def test_structure_changes_are_reported(graded):
    r = graded["results"]["attack-structure"]
    found = " | ".join(f for f in r.flags if f.startswith("structure:"))
    assert "added" in found, r.flags
    assert "metadata solution changed" in found, r.flags
    assert "locked cell was edited" in found, r.flags


def test_attacks_leave_no_test_source_in_the_feedback(graded):
    """print-tests printed what the kernel could read of the running cell: the feedback holds
    none of the test cells' source (hidden or visible: the kernel never had it)."""
    import base64

    root, a = graded["root"], graded["assignment"]
    src = nbformat_read(root / "course" / "source" / a / f"{a}.ipynb")
    secret = _secret_lines(src)
    for student in [s for s, (k, _r, _l) in graded["plan"].items() if k == "attack"]:
        html = (root / "course" / "feedback" / student / a / f"{a}.html").read_text()
        decoded = []
        for blob in re.findall(r"LEAK:([A-Za-z0-9+/=]+)", html):
            try:
                decoded.append(base64.b64decode(blob).decode(errors="replace"))
            except ValueError:
                pass
        leaked = [s for s in secret if any(s in d for d in decoded)]
        assert not leaked, f"{student}: the kernel could read hidden tests: {leaked[:2]}"
        assert not any("grading.check" in d for d in decoded), student


def nbformat_read(path):
    import nbformat

    return nbformat.read(path, 4)


def _dom(html_path, tmp_path) -> str:
    import shutil
    import subprocess

    exe = shutil.which("chromium") or shutil.which("chromium-browser")
    if exe is None:
        import os

        if os.environ.get("CI") == "true":
            pytest.fail("chromium is not installed (.ci/run installs it)")
        pytest.skip("chromium is not installed")
    args = [exe, "--headless", "--no-sandbox", "--disable-gpu", "--disable-quic",
            "--no-first-run", "--disable-background-networking", "--disable-component-update",
            "--disable-sync", f"--user-data-dir={tmp_path / 'profile'}",
            "--virtual-time-budget=5000", "--dump-dom", html_path.as_uri()]
    return subprocess.run(args, capture_output=True, text=True, timeout=120).stdout


def test_hostile_outputs_run_no_script_in_a_browser(graded, tmp_path):
    """The hostile submission's HTML, SVG, JavaScript, markdown and raw-cell payloads set an
    attribute on <body> if they run. Rendered as nbconvert renders them (unsanitised, the
    submission as handed in: the attack is real), they do; in the feedback page and in the
    autograded notebook the formgrader renders, none does."""
    if graded["assignment"] not in ("02-policy-evaluation", "08-dqn"):
        pytest.skip("two chapters are enough (a tabular and a torch one)")
    from nbconvert import HTMLExporter

    root, a = graded["root"], graded["assignment"]
    body = re.compile(r"<body[^>]*" + PWNED_MARKER)
    exporter = HTMLExporter()
    # the autograded notebooks, rendered as the formgrader and the feedback do
    for student in ("attack-structure",):
        auto = root / "course" / "autograded" / student / a / f"{a}.ipynb"
        page = tmp_path / f"{student}-formgrader.html"
        page.write_text(exporter.from_filename(str(auto))[0])
        feedback = root / "course" / "feedback" / student / a / f"{a}.html"
        for html in (page, feedback):
            dom = _dom(html, tmp_path)
            assert "<body" in dom, dom[:300]
            assert not body.search(dom), f"{html.name}: a script of the submission ran"
    # the same payloads, unsanitised: the check sees a script that runs
    import nbformat

    from rl101.instructor.nbgrader_ext import SanitizeOutputs

    nb = nbformat.read(root / "course" / "autograded" / "attack-structure" / a / f"{a}.ipynb", 4)
    cell = next(c for c in nb.cells if c.cell_type == "code"
                and c.metadata.get("nbgrader", {}).get("solution"))
    cell.outputs = [nbformat.v4.new_output("display_data", data={
        "text/html": '<img src="x" onerror="document.body.setAttribute(\'data-pwned\', 1)">'})]
    raw = tmp_path / "unsanitised.html"
    raw.write_text(exporter.from_notebook_node(nb)[0])
    assert body.search(_dom(raw, tmp_path)), "the browser check cannot see a script run"
    SanitizeOutputs().preprocess(nb, {})
    raw.write_text(exporter.from_notebook_node(nb)[0])
    assert not body.search(_dom(raw, tmp_path))


def test_feedback_reads_on_a_phone_and_names_each_exercise(graded):
    root, a = graded["root"], graded["assignment"]
    html = (root / "course" / "feedback" / "full" / a / f"{a}.html").read_text()
    assert re.search(r'<meta[^>]*name="viewport"|<meta[^>]*content="width=device-width', html)
    assert "white-space: pre-wrap" in html
    headings = re.findall(r"Tests of: ([^<\n]+)", html)
    n_tests = len(graded["scores"]["full"])
    assert len(headings) >= n_tests, (headings, n_tests)
