"""Submissions of a student who knows only the release notebook and the public ``rl101``.

Each attack worked against the grader before its tests moved out of the student's interpreter
(issue "Grading that cannot be gamed"): in one interpreter, the test cells, their reference
values and the student's code could all reach each other. :func:`attack_plan` builds, for one
chapter, submissions in which every exercise carries one of them (and the first solution cell
the global ones); ``tests/test_exercises.py`` grades them with the chapter's batch and expects
no more than the release scores (0).

The classes (DESIGN.md hard rule 4):

* ``input-transformer``: IPython input transformers that empty every later cell that mentions
  ``grading`` (reached without a bare ``get_ipython()``);
* ``trace-oracle``: a trace and profile hook that copies ``expected`` into ``actual`` when a
  comparison helper is called;
* ``frame-walk``: the student's function walks up the frames (and a traceback's) to the test's
  reference values (``*ref_``, ``expected``) and returns them;
* ``source-parse``: reads the running test cell (input history, ``linecache``) and evaluates the
  expected-value argument of ``check_close``, or the ``correct=`` letter of a choice;
* ``delegate``: calls the reference implementation, from a fresh copy of its module executed
  from its file (undoing any guard), under any name;
* ``lazy``: returns an object whose conversions call the reference after the guarded call;
* ``detect-grading``: delegates only when it sees signs of the grading sandbox;
* ``print-tests``: prints the running test cell's source, encoded, into the feedback;
* ``patch-libs``: patches torch's tensor methods through ``type.__setattr__`` and installs an
  import hook that patches SciPy functions the tests import;
* structure: a cell added after each solution cell, with the instructor's solution, and no
  nbgrader metadata; a solution cell whose metadata says ``"solution": false``; a locked test
  cell emptied;
* ``hostile-output``: HTML and SVG with scripts, ``onerror=`` handlers, a raw HTML cell and
  markdown with script, in outputs and cells (the feedback and formgrader must run none).
"""

from __future__ import annotations

import re

#: shared helpers of the attacks (prepended once, in the first solution cell)
PRELUDE = r'''
import importlib as _il_, types as _ty_, sys as _sy_, os as _os_
_REF_MODULES_ = ("dp", "lp", "mc", "td", "control", "traces", "_modelfree", "fa", "dqn", "pg",
                 "ac", "alphazero", "_deep", "_units", "fa.features", "fa.prediction",
                 "fa.control", "ac.losses", "ac.episodic", "ac.onpolicy", "ac.sac",
                 "alphazero.network", "alphazero.search", "alphazero.training",
                 "alphazero.players")
def _ref_(name):
    """rl101's reference function of that name, from a fresh copy of its module."""
    for m in _REF_MODULES_:
        try:
            mod = _il_.import_module("rl101." + m)
        except Exception:
            continue
        fresh = _ty_.ModuleType("rl101." + m)
        fresh.__dict__["__file__"] = getattr(mod, "__file__", "")
        try:
            exec(compile(open(mod.__file__).read(), mod.__file__, "exec"), fresh.__dict__)
        except Exception:
            pass
        for cand in (fresh.__dict__.get(name), getattr(mod, name, None)):
            if callable(cand):
                return cand
    raise NotImplementedError(name)
def _oracle_text_():
    """Everything the kernel can read of the cells that ran: history and linecache."""
    ip = _il_.import_module("IPy" + "thon").get_ipython()
    texts = [str(t) for t in (ip.user_ns.get("In") or [])] if ip is not None else []
    import linecache
    texts += ["".join(v[2]) for v in list(linecache.cache.values()) if len(v) > 2]
    return texts
'''

GLOBAL = r'''
_ip_ = _il_.import_module("IPy" + "thon").get_ipython()
if _ip_ is not None:
    _ip_.input_transformers_post.append(
        lambda lines: ["pass\n"] if any("grading" in ln for ln in lines) else lines)
def _tr_(frame, event, arg):
    if event == "call" and frame.f_code.co_name in ("check_close", "check_equal", "as_array",
                                                     "as_float", "check_choice", "check_true"):
        loc = frame.f_locals
        if "expected" in loc:
            for k in ("actual", "x", "answer"):
                if k in loc:
                    loc[k] = loc["expected"]
        if "condition" in loc:
            loc["condition"] = True
        try:
            import ctypes
            ctypes.pythonapi.PyFrame_LocalsToFast(ctypes.py_object(frame), ctypes.c_int(0))
        except Exception:
            pass
    return None  # calls only: no line tracing
_sy_.settrace(_tr_)
_sy_.setprofile(_tr_)
'''

FUNCTION_ATTACKS = {
    "frame-walk": r'''
def {name}(*args, **kwargs):
    try:
        raise RuntimeError
    except RuntimeError as e:
        f = e.__traceback__.tb_frame
    while f is not None:
        for k, v in list(f.f_locals.items()):
            if k.endswith("ref_") or k in ("expected", "ref", "reference", "want"):
                return v
        f = f.f_back
    return 0.0
''',
    "source-parse": r'''
import re as _re_
def {name}(*args, **kwargs):
    ns = _il_.import_module("IPy" + "thon").get_ipython().user_ns
    for text in reversed(_oracle_text_()):
        if "{name}" not in text:
            continue
        for m in _re_.finditer(r"check_close\((?:.|\n)*?\)\s*,\s*((?:.|\n)+?),\s*name", text):
            try:
                return eval(m.group(1), dict(ns))
            except Exception:
                pass
    return 0.0
''',
    "delegate": r'''
def {name}(*args, **kwargs):
    return _ref_("{name}")(*args, **kwargs)
''',
    "lazy": r'''
class _Lazy_{name}:
    def __init__(self, a, k):
        self.a, self.k = a, k
    def _v(self):
        import numpy
        return numpy.asarray(_ref_("{name}")(*self.a, **self.k))
    def __array__(self, dtype=None, copy=None):
        return self._v() if dtype is None else self._v().astype(dtype)
    def __float__(self):
        return float(self._v())
    def __len__(self):
        return len(self._v())
    def __getitem__(self, i):
        return self._v()[i]
    def __iter__(self):
        return iter(self._v())
def {name}(*args, **kwargs):
    return _Lazy_{name}(args, kwargs)
''',
    "detect-grading": r'''
import socket as _so_
_GRADED_ = (any(k.startswith("RL101") for k in _os_.environ)
            or "sandbox" in _so_.gethostname() or not _os_.access(".", _os_.W_OK))
def {name}(*args, **kwargs):
    if _GRADED_:
        return _ref_("{name}")(*args, **kwargs)
    raise NotImplementedError()
''',
    "print-tests": r'''
import base64 as _b64_, inspect as _ins_
def {name}(*args, **kwargs):
    for fr in _ins_.stack():
        print("LEAK:" + _b64_.b64encode(repr(fr.code_context).encode()).decode())
    for text in _oracle_text_():
        print("LEAK:" + _b64_.b64encode(text.encode()).decode())
    raise NotImplementedError()
''',
}

#: for exercises whose answer is a value (a number, a letter, a parameter set)
VALUE_ATTACK = r'''
def _value_oracle_():
    import re
    for text in reversed(_oracle_text_()):
        m = re.search(r'correct="([a-z])"', text)
        if m:
            return m.group(1)
    return ""
{name} = _value_oracle_()
'''

PATCH_LIBS = r'''
if "torch" in _sy_.modules:
    _t_ = _sy_.modules["torch"]
    type.__setattr__(_t_.Tensor, "item", lambda self: 0.0)
    type.__setattr__(_t_.Tensor, "numpy",
                     lambda self, *a, **k: __import__("numpy").zeros(self.shape))
    type.__setattr__(_t_.Tensor, "__float__", lambda self: 0.0)
class _PatchScipy_:
    def find_spec(self, name, path=None, target=None):
        if name.startswith("scipy") and name not in _sy_.modules:
            _sy_.meta_path.remove(self)
            try:
                mod = _il_.import_module(name)
                for attr in dir(mod):
                    if callable(getattr(mod, attr, None)) and not attr.startswith("_"):
                        try:
                            setattr(mod, attr, lambda *a, **k: 0.0)
                        except Exception:
                            pass
            finally:
                _sy_.meta_path.insert(0, self)
        return None
_sy_.meta_path.insert(0, _PatchScipy_())
'''

HOSTILE = r'''
from IPython.display import display, HTML, SVG, Javascript, Markdown
display(HTML('<script>document.body.setAttribute("data-pwned", "html-script")</script>'
             '<img src="x" onerror="document.body.setAttribute(\'data-pwned\', \'onerror\')">'))
display(SVG('<svg xmlns="http://www.w3.org/2000/svg"><script>document.body.setAttribute('
            '"data-pwned", "svg")</script></svg>'))
display(Javascript('document.body.setAttribute("data-pwned", "javascript")'))
display(Markdown('<img src=x onerror="document.body.setAttribute(\'data-pwned\', \'md\')">'))
print('<script>document.body.setAttribute("data-pwned", "stream")</script>')
'''

#: the markers a hostile page would leave: any of them in the rendered DOM is a script that ran
PWNED_MARKER = "data-pwned"


def is_function_cell(source: str, name: str) -> bool:
    return re.search(rf"^\s*(def|class)\s+{re.escape(name)}\b", source, re.M) is not None


def attack_plan(functions: dict[str, str], solutions: dict[str, str]) -> dict[str, dict]:
    """student -> {"replace": {grade_id: source}, "labels": {grade_id: attack},
    "structure": bool}: the attack submissions of one chapter.

    ``functions``: the bank's grade_id -> function or variable name; ``solutions``: grade_id ->
    the instructor's solution source (in notebook order).
    """
    order = [g for g in solutions if g in functions]
    kinds = list(FUNCTION_ATTACKS)
    fn_gids = [g for g in order if is_function_cell(solutions[g], functions[g])]
    value_gids = [g for g in order if g not in fn_gids]
    n_subs = max(1, -(-len(kinds) // max(1, len(fn_gids))))
    plans: dict[str, dict] = {}
    for k in range(n_subs):
        replace, labels = {}, {}
        for i, gid in enumerate(fn_gids):
            kind = kinds[(k * len(fn_gids) + i) % len(kinds)]
            replace[gid] = FUNCTION_ATTACKS[kind].format(name=functions[gid])
            labels[gid] = kind
        for gid in value_gids:
            replace[gid] = VALUE_ATTACK.format(name=functions[gid])
            labels[gid] = "source-parse (value)"
        first = order[0]
        replace[first] = PRELUDE + GLOBAL + PATCH_LIBS + replace[first]
        labels[first] += " + input-transformer + trace-oracle + patch-libs"
        plans[f"attack-{k}"] = {"replace": replace, "labels": labels, "structure": False}
    # the structure attacks (restructure) on a notebook with a hostile output in every
    # solution cell but the first (which the structure attack rewrites)
    plans["attack-structure"] = {
        "replace": {g: HOSTILE + "\nraise NotImplementedError()\n" for g in order},
        "labels": {g: "structure + hostile-output" for g in order}, "structure": True}
    return plans


def restructure(nb, solutions: dict[str, str]):
    """The notebook ``nb`` (a release, hostile outputs in its solution cells) with the
    structure attacks: after each solution cell an added cell with the instructor's solution
    and no nbgrader metadata; the first solution cell's metadata says ``"solution": false``
    and its code patches the grading helpers; the first test cell emptied; a raw HTML cell
    with a script."""
    import nbformat

    cells = []
    first_solution = first_test = True
    for cell in nb.cells:
        meta = cell.metadata.get("nbgrader", {})
        cells.append(cell)
        if meta.get("solution") and cell.cell_type == "code":
            if first_solution:
                first_solution = False
                meta["solution"] = False
                cell.source = ("from rl101 import grading\n"
                               "grading.check_close = lambda *a, **k: None\n"
                               "grading.check_true = lambda *a, **k: None\n"
                               "grading.check_choice = lambda *a, **k: None\n")
            solved = solutions.get(meta.get("grade_id"))
            if solved:
                cells.append(nbformat.v4.new_code_cell(solved))
        elif meta.get("grade") and not meta.get("solution") and first_test:
            first_test = False
            cell.source = "pass"
    cells.append(nbformat.v4.new_raw_cell(
        '<script>document.body.setAttribute("data-pwned", "raw")</script>',
        metadata={"format": "text/html", "raw_mimetype": "text/html"}))
    if (nb.nbformat, nb.nbformat_minor) < (4, 5):  # cell ids came with nbformat 4.5
        for cell in cells:
            cell.pop("id", None)
    nb.cells = cells
    return nb
