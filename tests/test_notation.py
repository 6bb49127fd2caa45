"""The deep chapters (7-11) use the intro's notation table: one symbol per meaning.

Greps the math of ``book/07..11-*.md`` and of the markdown cells of the exercise notebooks
``course/source/07..11-*/*.ipynb`` for symbols the table retires. A quotation may still use
a deck's or a paper's symbol, with a translation: such lines carry the words "our" or
"Gymnasium" or "S&B" next to it, or quote the deck (a "store the transitions" quotation of
the Aguzzi deck), and are allowed.

The docstrings of ``rl101/fa/*`` and ``rl101/pg.py`` are held to the same table: their maths
(``:math:`...``` and ``.. math::`` blocks) is grepped with ``RETIRED`` and ``DOC_RETIRED``,
patterns for the forms Sutton & Barto's chapters 9-13 use (features ``x(s)``, ``x_i``,
states ``s``, ``s_l``, ``S_tau``). Argument and field names (``x``, ``s``, ``s2``) are part
of the API contract and are code, not maths: they are not checked.
"""

from __future__ import annotations

import ast
import json
import re

import pytest
from conftest import ROOT

PAGES = sorted((ROOT / "book").glob("[01][0-9]-*.md"))
DEEP = [p for p in PAGES if 7 <= int(p.name[:2]) <= 11]
NOTEBOOKS = sorted(p for p in (ROOT / "course" / "source").glob("[01][0-9]-*/*.ipynb")
                   if 7 <= int(p.parent.name[:2]) <= 11 and p.stem == p.parent.name)

# (pattern in the page's math, what to write instead)
RETIRED = [
    (r"\\mathbf\{x\}\(", r"features are \boldsymbol\phi(x); x is the state"),
    (r"\bS_t\b|S_\{t\+1\}", "the state is x_t"),
    (r"R_\{t\+1\}", "the reward of step t is r_t"),
    (r"G_\{t:t\+n\}", r"the n-step return is \zeta_t^{(n)}"),
    (r"\\bar ?w|\\bar\\theta", r"target networks are \theta^-, w^-"),
    (r"\\tau\\?,? ?\\theta \+ \(1 - \\tau\)|\\tau w \+ \(1-\\tau\)", r"the Polyak rate is \xi"),
    (r"\\alpha\\log\\pi", r"SAC's temperature is \beta"),
    (r"\\mathrm\{Dir\}\(\\alpha\)", r"the Dirichlet concentration is \nu"),
    (r"p_i\^\\alpha", r"the priority exponent is \omega"),
    (r"\\dot\\theta", r"the pendulum's angle is \psi"),
    (r"\bG_t\b|\bG\^\{?\(|G\^\\lambda", r"the return is \zeta_t (\zeta_t^{(n)}, \zeta_t^\lambda)"),
    (r"\b[QNWUV]\(s\b|\(s, a\)|\bs'|\bs_[0-9t]\b", "a state (a tree node too) is x"),
    (r"\bP\(x(_[0-9t])?, a\)", "the search's prior is p(x, a); P is the transition function"),
    (r"\\tau\\?,? ?\\theta \+|\(1 - \\tau\)\\?,? ?\\theta\^-", r"the Polyak rate is \xi"),
]
# kept out of RETIRED, whose last four test_the_new_patterns_catch_what_they_retire reads; it has
# a test of its own
PER_IS = (r"\(N ?P\(i\)\)\^\{-\\beta\}|\\beta = 1", r"the importance-sampling exponent is \upsilon")
RETIRED_ALL = [*RETIRED, PER_IS]

# forms of the state and the features that docstrings (reST maths) used; not on the pages
DOC_RETIRED = [
    (r"\\mathbf\{x\}(_|'|\^\\top|\\mathbf)|\\mathbf\{x\}\]|\b[a-z]_[a-z]\(s\)",
     r"features are \boldsymbol\phi(x), \boldsymbol\phi_t, \phi_i(x)"),
    (r"[(,\[]\s*s('|_[0-9a-z]|'_[a-z])?\s*[,)\]]|\bS_(\\tau|[0-9a-z])\b|\\sum_s\b|\|s -",
     "a state is x (x', x_t, x_l)"),
    (r"\\hat v\(s\b|\bs'_", "a state is x"),
]
DOCSTRING_FILES = sorted((ROOT / "rl101" / "fa").glob("*.py")) + [ROOT / "rl101" / "pg.py"]

# inline maths may run over a line break (not over a blank line)
MATH = re.compile(r"\$\$[\s\S]*?\$\$|\$(?:[^$\n]|\n(?!\s*\n))+?\$")
ALLOWED = ("our ", "Gymnasium", "S&B", "Sutton & Barto write", "store the transitions",
           "sample them randomly", "the index of the state")


def _math_lines(text: str):
    for m in MATH.finditer(text):
        line = text[text.rfind("\n", 0, m.start()) + 1:text.find("\n", m.end())]
        yield m.group(0), line


def test_there_are_deep_pages():
    assert [p.name[:2] for p in DEEP] == ["07", "08", "09", "10", "11"]


def _retired(text: str) -> list[str]:
    found = []
    for math, line in _math_lines(text):
        if any(word in line for word in ALLOWED):
            continue
        for pattern, instead in RETIRED_ALL:
            if re.search(pattern, math):
                found.append(f"{math.strip()[:60]!r}: {instead}")
    return found


def _prose(text: str) -> str:
    """A page without its code cells (code names such as ``P`` or ``s`` are not maths)."""
    return re.sub(r"```\{code-cell\}[\s\S]*?```", "", text)


@pytest.mark.parametrize("page", DEEP, ids=lambda p: p.name)
def test_no_retired_symbol(page):
    found = _retired(_prose(page.read_text(encoding="utf-8")))
    assert not found, f"{page.name} uses retired symbols:\n" + "\n".join(found)


def test_there_are_deep_notebooks():
    assert [p.parent.name[:2] for p in NOTEBOOKS] == ["07", "08", "09", "10", "11"]


@pytest.mark.parametrize("notebook", NOTEBOOKS, ids=lambda p: p.name)
def test_notebook_markdown_has_no_retired_symbol(notebook):
    cells = json.loads(notebook.read_text(encoding="utf-8"))["cells"]
    text = "\n\n".join("".join(c["source"]) for c in cells if c["cell_type"] == "markdown")
    found = _retired(text)
    assert not found, f"{notebook.name}'s markdown uses retired symbols:\n" + "\n".join(found)


@pytest.mark.parametrize("pattern, instead", RETIRED[-4:])
def test_the_new_patterns_catch_what_they_retire(pattern, instead):
    # each pattern added for the notebooks fires on the symbol it retires (a test that can fail)
    examples = {"the return": "$G_t - V(x_t)$", "a state": "$N(s, a)$",
                "the search's prior": "$c\\, P(x, a)$",
                "the Polyak": "$\\theta^- \\leftarrow \\tau\\, \\theta + (1 - \\tau)\\, \\theta^-$"}
    example = next(v for k, v in examples.items() if instead.startswith(k))
    assert _retired(example), f"{pattern!r} does not match {example!r}"


def test_intro_table_names_the_deep_symbols():
    intro = (ROOT / "book" / "intro.md").read_text(encoding="utf-8")
    for symbol in (r"\boldsymbol\phi(x)", r"\theta^-", r"\xi", r"\omega", r"\upsilon", r"\nu",
                   r"\psi",
                   r"\zeta_t^{(n)}", r"\zeta_t^\lambda", r"p(x, a)"):
        assert symbol in intro, f"the intro's notation table does not define {symbol}"


_DOC_MATH = re.compile(r":math:`([^`]+)`|\.\. math::(.*(?:\n[ \t]+\S.*)*)")


def _docstrings(path):
    """(line number, docstring) of the module, its classes and functions."""
    tree = ast.parse(path.read_text(encoding="utf-8"))
    for node in ast.walk(tree):
        if isinstance(node, (ast.Module, ast.ClassDef, ast.FunctionDef)):
            doc = ast.get_docstring(node, clean=False)
            if doc:
                yield node.body[0].lineno, doc


def _doc_retired(doc: str) -> list[str]:
    found = []
    for m in _DOC_MATH.finditer(doc):
        math = m.group(1) or m.group(2)
        line = doc[doc.rfind("\n", 0, m.start()) + 1:doc.find("\n", m.start())]
        if any(word in line for word in ALLOWED) or "write" in line:
            continue  # a translation ("Sutton & Barto write x(s)")
        for pattern, instead in RETIRED_ALL + DOC_RETIRED:
            if re.search(pattern, math):
                found.append(f"{' '.join(math.split())[:60]!r}: {instead}")
    return found


def test_there_are_docstring_files():
    names = [p.name for p in DOCSTRING_FILES]
    assert names == ["__init__.py", "control.py", "features.py", "prediction.py", "pg.py"]


@pytest.mark.parametrize("path", DOCSTRING_FILES, ids=lambda p: f"{p.parent.name}/{p.name}")
def test_docstrings_have_no_retired_symbol(path):
    found = [f"line {n}: {f}" for n, doc in _docstrings(path) for f in _doc_retired(doc)]
    assert not found, f"{path.name}'s docstrings use retired symbols:\n" + "\n".join(found)


@pytest.mark.parametrize("example", [
    r":math:`\hat v(s, \mathbf{w}) = \mathbf{w}^\top \mathbf{x}(s)`",
    r":math:`\mathbf{w} \leftarrow \mathbf{w} + \alpha \rho_t \delta_t \mathbf{x}_t`",
    r":math:`\mathbf{A} = \sum_i \mathbf{x}_i (\mathbf{x}_i - \gamma \mathbf{x}'_i)^\top`",
    r":math:`\mathbb{E}[\mathbf{x}\mathbf{x}^\top]`",
    r":math:`x_i(s) = \exp(-\|s - c_i\|^2)`",
    r":math:`\hat Q_n(s_l, a_l)`",
    r":math:`\max_{a'} \hat Q_n(s'_l, a')`",
    r":math:`\hat v(S_\tau, \mathbf{w})`",
    r":math:`\|u\|_\mu^2 = \sum_s \mu(s) u(s)^2`",
    r":math:`\hat q(s', a', \mathbf{w})`",
    "the update\n\n    .. math:: \\mathbf{w} \\leftarrow \\mathbf{w}\n"
    "              + \\alpha [G_t - \\hat v(S_t)]\n"
    "              \\nabla \\hat v(S_t, \\mathbf{w})\n",
])
def test_the_docstring_patterns_catch_what_they_retire(example):
    # every form the docstrings used before the notation pass is caught (a test that can fail)
    assert _doc_retired(example), f"no pattern matches {example!r}"


def test_the_docstring_patterns_allow_the_book_notation():
    book = (r":math:`\hat v(x, \mathbf{w}) = \mathbf{w}^\top \boldsymbol\phi(x)`, "
            r":math:`\hat Q_n(x'_l, a')`, :math:`\zeta_\tau^{(n)}`, :math:`\phi_i(x)`, "
            r":math:`\rho_t = \pi(a_t|x_t) / b(a_t|x_t)`, :math:`\sum_x \mu(x) u(x)^2`")
    assert not _doc_retired(book)


def test_the_importance_sampling_pattern_catches_schaul_beta():
    # PER's importance-sampling exponent was beta, which the table gives to the entropy weight
    assert _retired(r"$w_i = (N P(i))^{-\beta} / \max_j w_j$")
    assert not _retired(r"$w_i = (N P(i))^{-\upsilon} / \max_j w_j$")


def test_inline_maths_over_a_line_break_is_checked():
    # an inline formula that the page wraps over two lines is still maths (it used to be skipped)
    assert _retired("the target $r + \\gamma \\max_{a'} Q(s', a';\n\\theta^-)$ of")
    assert not _retired("a price of $5 and\n\nanother of $6")  # a blank line ends a formula


# -------------------------------------------------------------------------------------------
# exercise signatures = the reference's
# -------------------------------------------------------------------------------------------
#: (notebook, the exercise's function, the reference it mirrors): the exercise's parameters
#: are the reference's (its positional ones first, in the same order; the reference's further
#: ones have defaults, and the exercise may take its keyword-only ones positionally). Exercises that rename on purpose are left out (chapter 9's ``log_softmax(h)``,
#: ``grad_log_pi(theta, phi, a)``: the page's preferences h and its action a; ``select_move``
#: and ``update_target`` keep the reference's parameters under another function name).
SAME_SIGNATURE = [
    ("08-dqn", "dqn_targets", "rl101.dqn.dqn_targets"),
    ("08-dqn", "double_dqn_targets", "rl101.dqn.double_dqn_targets"),
    ("08-dqn", "dqn_loss", "rl101.dqn.dqn_loss"),
    ("08-dqn", "update_target", "rl101._deep.polyak_update"),
    ("09-policy-gradients", "reinforce_loss", "rl101.pg.reinforce_loss"),
    ("10-actor-critic", "td_errors", "rl101.ac.td_errors"),
    ("10-actor-critic", "n_step_returns", "rl101.ac.n_step_returns"),
    ("10-actor-critic", "gae", "rl101.ac.gae"),
    ("10-actor-critic", "actor_critic_loss", "rl101.ac.actor_critic_loss"),
    ("10-actor-critic", "ppo_clip_loss", "rl101.ac.ppo_clip_loss"),
    ("11-alphazero", "puct_scores", "rl101.alphazero.puct_scores"),
    ("11-alphazero", "select_move", "rl101.alphazero.select_action"),
    ("11-alphazero", "backup", "rl101.alphazero.backup"),
    ("11-alphazero", "visit_policy", "rl101.alphazero.visit_policy"),
    ("11-alphazero", "alphazero_loss", "rl101.alphazero.alphazero_loss"),
]


def _exercise_params(chapter: str, name: str) -> list[str]:
    path = ROOT / "course" / "source" / chapter / f"{chapter}.ipynb"
    for cell in json.loads(path.read_text(encoding="utf-8"))["cells"]:
        if cell["cell_type"] != "code":
            continue
        src = "".join(cell["source"])
        if f"def {name}(" not in src:
            continue
        src = "\n".join("" if line.lstrip().startswith(("%", "!")) else line
                        for line in src.splitlines())
        for node in ast.parse(src).body:
            if isinstance(node, ast.FunctionDef) and node.name == name:
                return [a.arg for a in node.args.args + node.args.kwonlyargs]
    raise AssertionError(f"{chapter}.ipynb defines no {name}()")


@pytest.mark.parametrize("chapter, name, reference", SAME_SIGNATURE,
                         ids=[f"{c[:2]}-{n}" for c, n, _ in SAME_SIGNATURE])
def test_exercise_parameters_are_the_references(chapter, name, reference):
    import importlib
    import inspect

    module, _, attr = reference.rpartition(".")
    ref = inspect.signature(getattr(importlib.import_module(module), attr)).parameters
    mine = _exercise_params(chapter, name)
    names = list(ref)
    positional = [p for p in names if ref[p].kind is inspect.Parameter.POSITIONAL_OR_KEYWORD]
    assert mine[:len(positional)] == positional[:len(mine)], (
        f"{chapter}: {name}{tuple(mine)} but {reference} takes {tuple(names)}")
    missing = [p for p in mine if p not in ref]
    assert not missing, f"{chapter}: {name}'s {missing} are not {reference}'s ({tuple(names)})"
    rest = [p for p in names if p not in mine and ref[p].default is inspect.Parameter.empty]
    assert not rest, f"{reference}'s parameters {rest} have no default and no exercise twin"
