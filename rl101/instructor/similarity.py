"""``rl101 similarity NN-slug``: who copied rl101's own source, and who copied whom.

Every exercise asks students to write something that the course also ships: ``rl101`` is
public and its reference implementations are the chapters' subject. This module compares each
student's solution cells (the nbgrader cells with ``solution: true``, matched by ``grade_id``)
with

* the rl101 reference code of the exercise: the functions of the modules that the chapter's
  registry row names (:data:`rl101.instructor.chapters.CHAPTERS`), each with the rl101
  helpers it calls; an exercise maps to the functions whose names correspond to the ones its
  solution defines (``q_update`` -> ``rl101.control.q_update``, ``policy_evaluation_linear``
  -> ``rl101.dp.policy_evaluation``, ``train_dqn`` -> ``rl101.dqn.dqn``), else to every
  function of those modules;
* every other student's same cell.

The method is MOSS's (Schleimer, Wilkerson and Aiken, "Winnowing: local algorithms for document
fingerprinting", SIGMOD 2003), over Python's own :mod:`tokenize` output:

1. **normalise**: comments, docstrings and line breaks inside brackets are dropped; every
   identifier becomes ``V`` except keywords, builtins (``len``, ``range``, ``float``...), the
   common module aliases (``np``, ``torch``, ``nn``, ``F``, ``math``), attribute names
   (``.max``, ``.shape``) and keyword-argument names (``dtype=``); numbers become ``N`` and
   strings ``S``. Renaming, reformatting and re-commenting change nothing;
2. **fingerprint per statement**: the token k-grams (``k`` tokens) never cross a logical line,
   and each line is winnowed on its own (the minimum hash of every window of ``window``
   consecutive k-grams; a line shorter than ``k`` tokens, but of 3 tokens or more, is one
   fingerprint). A cell's fingerprints are a *set*, so reordering independent statements
   changes nothing either;
3. **subtract the release**: fingerprints that occur anywhere in the release notebook's code
   (the starter code, the signatures, the visible tests, ``raise NotImplementedError()``) are
   the course's, not the student's, and are ignored; so are, between students, fingerprints
   that more than ``max_holders`` students share in that cell (MOSS's ``-m``);
4. **score**: against rl101, the share of the student's own fingerprints found in the
   reference function (with its helpers); between two students, the share of the smaller
   set found in the other. A case is *flagged* when its score reaches the threshold **and**
   the matching code covers at least ``min_tokens`` normalised tokens (a three-line
   ``q_update`` is the same for everyone who gets it right: too short to judge). Pairs are
   found through an inverted index (fingerprint -> students), so only students who share a
   fingerprint are ever compared.

copydetect (PyPI, the same winnowing) was evaluated and not used: it fingerprints whole files
at the character level, keeps number literals and docstrings, maps attribute names to ``V``,
lets reordered statements break its k-grams, compares every pair of files (quadratic), and
pulls matplotlib into the instructor install.

Thresholds live in ``course/similarity.toml`` (see :func:`load_settings`); the results go to
``course/similarity/<NN-slug>.html`` (side-by-side highlighted matches, a table sortable by
score; all student text HTML-escaped) and to the terminal, one line per flagged case. A
similarity flag is a prompt to look, never a grade change.
"""

from __future__ import annotations

import ast
import builtins
import hashlib
import html
import importlib.util
import io
import json
import keyword
import re
import time
import tokenize
from collections import Counter, defaultdict
from dataclasses import dataclass, field, fields, replace
from pathlib import Path

SOLUTION_BEGIN, SOLUTION_END = "### BEGIN SOLUTION", "### END SOLUTION"
HIDDEN_BEGIN, HIDDEN_END = "### BEGIN HIDDEN TESTS", "### END HIDDEN TESTS"
STUB = ("# YOUR CODE HERE", "raise NotImplementedError()")

#: identifiers kept as themselves: builtins and the module aliases every chapter uses
KEPT_NAMES = frozenset(n for n in dir(builtins) if not n.startswith("_")) | {
    "np", "torch", "nn", "F", "math", "self"}
_SKIP = {tokenize.COMMENT, tokenize.NL, tokenize.INDENT, tokenize.DEDENT, tokenize.ENCODING,
         tokenize.ENDMARKER}


# -- settings -------------------------------------------------------------------------------------
@dataclass(frozen=True)
class Settings:
    """The thresholds and fingerprint parameters (``course/similarity.toml``, all optional)."""

    threshold_reference: float = 0.85
    """Flag a cell when this share of its own fingerprints is in one rl101 function."""
    threshold_pair: float = 0.85
    """Flag two students when this share of the smaller fingerprint set is in the other."""
    min_tokens: int = 40
    """...and the matching code covers at least this many normalised tokens."""
    k: int = 5
    """Tokens per k-gram."""
    window: int = 4
    """Winnowing window, in k-grams: any match of ``k + window - 1`` tokens is seen."""
    max_holders: int = 20
    """Between students, ignore fingerprints that more than this many students have in that
    cell (MOSS's ``-m``): code that common is an idiom of the course, or a leak that the
    comparison with rl101 finds; it also keeps the pair count near linear."""


def load_settings(root: Path) -> Settings:
    """The settings of the course at ``root``: ``course/similarity.toml``'s ``[similarity]``
    table over the defaults of :class:`Settings`; ``ValueError`` naming a bad key or value."""
    import tomllib

    path = Path(root) / "course" / "similarity.toml"
    if not path.exists():
        return Settings()
    try:
        data = tomllib.loads(path.read_text(encoding="utf-8"))
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as exc:
        raise ValueError(f"{path}: not valid TOML ({exc})") from exc
    table = data.get("similarity", {})
    known = {f.name: f for f in fields(Settings)}
    unknown = sorted(set(table) - set(known))
    if unknown:
        raise ValueError(f"{path}: unknown setting(s) {', '.join(unknown)} in [similarity] "
                         f"(known: {', '.join(known)})")
    values = {}
    for name, value in table.items():
        want = float if known[name].type in ("float", float) else int
        if isinstance(value, bool) or not isinstance(value, (int, float)) \
                or (want is int and not isinstance(value, int)):
            kind = "a number" if want is float else "an integer"
            raise ValueError(f"{path}: {name} must be {kind}, got {value!r}")
        values[name] = want(value)
    s = replace(Settings(), **values)
    for name in ("threshold_reference", "threshold_pair"):
        if not 0 < getattr(s, name) <= 1:
            raise ValueError(f"{path}: {name} must be in (0, 1], got {getattr(s, name)}")
    for name in ("min_tokens", "k", "window", "max_holders"):
        if getattr(s, name) < 1:
            raise ValueError(f"{path}: {name} must be at least 1, got {getattr(s, name)}")
    return s


# -- normalising and fingerprinting -------------------------------------------------------------
@dataclass
class Code:
    """One piece of source text and its fingerprints.

    ``statements``: per logical line, the normalised tokens as ``(symbol, start, end)`` with
    character offsets into ``text``; ``prints``: fingerprint hash -> list of ``(statement,
    first token, last token)`` that produced it.
    """

    text: str
    statements: list[list[tuple[str, int, int]]] = field(default_factory=list)
    prints: dict[int, list[tuple[int, int, int]]] = field(default_factory=dict)

    @property
    def hashes(self) -> set[int]:
        return set(self.prints)

    def covered(self, hashes) -> int:
        """How many normalised tokens the fingerprints ``hashes`` cover."""
        seen = set()
        for h in hashes:
            for st, a, b in self.prints.get(h, ()):
                seen.update((st, i) for i in range(a, b + 1))
        return len(seen)

    def spans(self, hashes) -> list[tuple[int, int]]:
        """Merged ``(start, end)`` character ranges of ``text`` that ``hashes`` cover."""
        out = []
        for h in hashes:
            for st, a, b in self.prints.get(h, ()):
                toks = self.statements[st]
                out.append((toks[a][1], toks[b][2]))
        merged: list[tuple[int, int]] = []
        for a, b in sorted(out):
            if merged and a <= merged[-1][1] + 1:
                merged[-1] = (merged[-1][0], max(merged[-1][1], b))
            else:
                merged.append((a, b))
        return merged


def _raw_tokens(text: str):
    """``tokenize`` output of ``text``, robust to code that does not tokenize: on an error the
    tokens so far are kept and the rest is tokenized line by line, skipping bad lines."""
    lines = text.splitlines(keepends=True)
    starts = [0]
    for ln in lines:
        starts.append(starts[-1] + len(ln))

    def run(src_lines, row0):
        out = []
        try:
            for tok in tokenize.generate_tokens(io.StringIO("".join(src_lines)).readline):
                (r1, c1), (r2, c2) = tok.start, tok.end
                if r1 + row0 > len(lines) or r2 + row0 > len(lines) + 1:
                    continue
                out.append((tok.type, tok.string, r1 + row0, c1, r2 + row0, c2))
        except (tokenize.TokenError, IndentationError, SyntaxError):
            return out, False
        return out, True

    toks, ok = run(lines, 0)
    if not ok:  # keep whole lines before the failure, then go on line by line
        last = max((t[2] for t in toks), default=1)
        toks = [t for t in toks if t[4] < last]
        for i in range(last - 1, len(lines)):
            part, good = run([lines[i].lstrip()], i)
            if good:
                shift = len(lines[i]) - len(lines[i].lstrip())
                toks += [(t[0], t[1], t[2], t[3] + shift, t[4], t[5] + shift) for t in part
                         if t[0] not in (tokenize.NEWLINE, tokenize.ENDMARKER)]
                toks.append((tokenize.NEWLINE, "\n", i + 1, 0, i + 1, 0))
    return [(typ, s, starts[r1 - 1] + c1 if r1 - 1 < len(starts) else starts[-1],
             starts[r2 - 1] + c2 if r2 - 1 < len(starts) else starts[-1])
            for typ, s, r1, c1, r2, c2 in toks]


def _hide_magics(text: str) -> str:
    """IPython magics and shell lines (``%timeit``, ``!pip``) blanked to spaces (offsets kept)."""
    return "".join(re.sub(r"[^\r\n]", " ", ln) if ln.lstrip().startswith(("%", "!")) else ln
                   for ln in text.splitlines(keepends=True))


def normalise(text: str) -> list[list[tuple[str, int, int]]]:
    """The normalised statements of ``text`` (see the module docstring): one list per logical
    line of ``(symbol, start, end)``, docstring-only statements dropped."""
    raw = _raw_tokens(_hide_magics(text))
    statements: list[list[tuple[str, int, int]]] = []
    current: list[tuple[str, int, int]] = []
    kinds: list[int] = []
    depth = 0

    def close():
        if current and not all(k == tokenize.STRING for k in kinds):
            statements.append(list(current))
        current.clear()
        kinds.clear()

    for i, (typ, s, a, b) in enumerate(raw):
        if typ in _SKIP:
            continue
        if typ == tokenize.NEWLINE or (typ == tokenize.OP and s == ";" and depth == 0):
            close()
            continue
        if typ == tokenize.OP:
            depth += s in "([{"
            depth -= s in ")]}" and depth > 0
            sym = s
        elif typ == tokenize.NAME:
            prev = current[-1][0] if current else ""
            nxt = next((t for t in raw[i + 1:i + 3] if t[0] not in _SKIP), None)
            if keyword.iskeyword(s) or s in KEPT_NAMES:
                sym = s
            elif prev == ".":
                sym = s
            elif depth > 0 and nxt is not None and nxt[1] == "=":
                sym = s + "="  # a keyword argument: the callee's name, not the student's
            else:
                sym = "V"
        elif typ == tokenize.NUMBER:
            sym = "N"
        elif typ == tokenize.STRING:
            sym = "S"
        else:
            sym = s
        current.append((sym, a, b))
        kinds.append(typ)
    close()
    return statements


def _hash(symbols) -> int:
    return int.from_bytes(hashlib.blake2b("\x1f".join(symbols).encode(), digest_size=8)
                          .digest(), "big")


def fingerprint(text: str, *, k: int = 5, window: int = 4) -> Code:
    """Winnowed fingerprints of ``text``, per statement (see the module docstring)."""
    code = Code(text, normalise(text))
    for st, toks in enumerate(code.statements):
        syms = [t[0] for t in toks]
        if len(syms) < k:
            if len(syms) >= 3:
                code.prints.setdefault(_hash(syms), []).append((st, 0, len(syms) - 1))
            continue
        grams = [_hash(syms[i:i + k]) for i in range(len(syms) - k + 1)]
        chosen = set()
        for w in range(max(1, len(grams) - window + 1)):
            win = grams[w:w + window]
            j = max(i for i, h in enumerate(win) if h == min(win))  # rightmost minimum
            chosen.add(w + j)
        for i in sorted(chosen):
            code.prints.setdefault(grams[i], []).append((st, i, i + k - 1))
    return code


# -- notebooks ------------------------------------------------------------------------------------
class NotebookError(ValueError):
    """A notebook that cannot be read (the message says why)."""


def _source(cell) -> str:
    src = cell.get("source", "")
    if isinstance(src, list):
        src = "".join(s for s in src if isinstance(s, str))
    if not isinstance(src, str):
        raise NotebookError("a cell's source is neither text nor a list of lines")
    return src


def read_cells(path: Path) -> list[dict]:
    """The cells of the notebook at ``path`` (plain JSON, no schema validation: fast, and a
    broken notebook is a :class:`NotebookError` that says what is wrong)."""
    try:
        raw = Path(path).read_text(encoding="utf-8")
    except UnicodeDecodeError:
        raise NotebookError("the notebook is not UTF-8 text") from None
    except OSError as exc:
        raise NotebookError(f"cannot read the notebook ({exc.strerror})") from None
    try:
        nb = json.loads(raw)
    except json.JSONDecodeError as exc:
        raise NotebookError(f"the notebook is not valid JSON (line {exc.lineno}, column "
                            f"{exc.colno}: {exc.msg})") from None
    if not isinstance(nb, dict) or not isinstance(nb.get("cells"), list):
        raise NotebookError("the notebook has no list of cells")
    if not all(isinstance(c, dict) for c in nb["cells"]):
        raise NotebookError("a cell of the notebook is not a JSON object")
    return nb["cells"]


def solution_cells(cells: list[dict]) -> dict[str, str]:
    """grade_id -> source of every solution code cell."""
    out = {}
    for c in cells:
        meta = c.get("metadata")
        nbg = meta.get("nbgrader") if isinstance(meta, dict) else None
        if isinstance(nbg, dict) and nbg.get("solution") and c.get("cell_type") == "code" \
                and isinstance(nbg.get("grade_id"), str):
            out[nbg["grade_id"]] = _source(c)
    return out


def strip_solution(source: str) -> str:
    """A source cell as nbgrader releases it: each ``### BEGIN SOLUTION`` ...
    ``### END SOLUTION`` region becomes the stub, hidden tests are dropped."""
    out, skip = [], False
    for ln in source.splitlines():
        if SOLUTION_BEGIN in ln or HIDDEN_BEGIN in ln:
            indent = ln[: len(ln) - len(ln.lstrip())]
            if SOLUTION_BEGIN in ln:
                out += [indent + s for s in STUB]
            skip = True
        elif SOLUTION_END in ln or HIDDEN_END in ln:
            skip = False
        elif not skip:
            out.append(ln)
    return "\n".join(out)


def release_code(root: Path, slug: str) -> list[str]:
    """The code cells of the release notebook: ``course/release/<slug>/<slug>.ipynb`` if it
    exists, else the source notebook with its solutions and hidden tests stripped."""
    rel = Path(root) / "course" / "release" / slug / f"{slug}.ipynb"
    if rel.exists():
        return [_source(c) for c in read_cells(rel) if c.get("cell_type") == "code"]
    src = Path(root) / "course" / "source" / slug / f"{slug}.ipynb"
    return [strip_solution(_source(c)) for c in read_cells(src) if c.get("cell_type") == "code"]


def defined_names(source: str) -> list[str]:
    """Top-level functions and classes that ``source`` defines (else its assigned names)."""
    text = "\n".join(ln for ln in source.splitlines() if not ln.lstrip().startswith(("%", "!")))
    try:
        tree = ast.parse(text)
    except SyntaxError:
        return re.findall(r"^(?:def|class)\s+(\w+)", text, flags=re.M)
    defs = [n.name for n in tree.body
            if isinstance(n, (ast.FunctionDef, ast.AsyncFunctionDef, ast.ClassDef))]
    if defs:
        return defs
    return [t.id for n in tree.body if isinstance(n, ast.Assign) for t in n.targets
            if isinstance(t, ast.Name)]


# -- the reference ------------------------------------------------------------------------------
@dataclass
class Unit:
    """One rl101 function or class, the rl101 helpers it calls, and their fingerprints."""

    name: str  # "rl101.dp.value_iteration"
    blocks: list[tuple[str, Code]]  # (name, code): the unit first, then its helpers
    hashes: set[int] = field(default_factory=set)


def _module_files(module: str) -> list[tuple[str, Path]]:
    spec = importlib.util.find_spec(module)
    if spec is None or spec.origin is None and not spec.submodule_search_locations:
        raise ValueError(f"no module {module!r}")
    if spec.submodule_search_locations:
        folder = Path(next(iter(spec.submodule_search_locations)))
        return [(module if p.name == "__init__.py" else f"{module}.{p.stem}", p)
                for p in sorted(folder.glob("*.py"))]
    return [(module, Path(spec.origin))]


class Reference:
    """The rl101 source that a chapter's exercises are compared with."""

    def __init__(self, modules, *, k: int, window: int):
        self.k, self.window = k, window
        self.defs: dict[str, dict[str, ast.AST]] = {}  # module -> top-level name -> node
        self.texts: dict[str, str] = {}
        self.imports: dict[str, dict[str, str]] = {}  # module -> local name -> "mod.name"
        self._codes: dict[str, Code] = {}
        self.units: dict[str, Unit] = {}
        own = []
        for m in modules:
            for name, _path in _module_files(m):
                self._load(name)
                own += [f"{name}.{d}" for d in self.defs.get(name, {})]
        for full in own:
            self.units[full] = self._unit(full)
        self.index: dict[int, list[str]] = defaultdict(list)
        for u in self.units.values():
            for h in u.hashes:
                self.index[h].append(u.name)

    def _load(self, module: str) -> bool:
        if module in self.defs:
            return True
        try:
            files = _module_files(module)
        except (ValueError, ImportError):
            return False
        path = dict(files).get(module)
        if path is None:
            return False
        text = path.read_text(encoding="utf-8")
        tree = ast.parse(text)
        self.texts[module] = text
        self.defs[module] = {n.name: n for n in tree.body
                             if isinstance(n, (ast.FunctionDef, ast.AsyncFunctionDef,
                                               ast.ClassDef))}
        package = module if path.name == "__init__.py" else module.rpartition(".")[0]
        imp = {}
        for n in tree.body:
            if isinstance(n, ast.ImportFrom):
                base = n.module or ""
                if n.level:
                    parts = package.split(".")[: len(package.split(".")) - n.level + 1]
                    base = ".".join(parts + ([base] if base else []))
                for a in n.names:
                    imp[a.asname or a.name] = f"{base}.{a.name}"
            elif isinstance(n, ast.Import):
                for a in n.names:
                    if a.asname:
                        imp[a.asname] = a.name
        self.imports[module] = imp
        return True

    def _code(self, full: str) -> Code:
        if full not in self._codes:
            module, _, name = full.rpartition(".")
            node = self.defs[module][name]
            text = ast.get_source_segment(self.texts[module], node, padded=True) or ""
            self._codes[full] = fingerprint(text, k=self.k, window=self.window)
        return self._codes[full]

    def _resolve(self, module: str, dotted: str) -> str | None:
        """``module.name`` of the rl101 function or class that ``dotted`` names in
        ``module`` (``helper``, ``_checks.check``, ``imported_name``), or ``None``."""
        head, _, rest = dotted.partition(".")
        if not rest and head in self.defs[module]:
            return f"{module}.{head}"
        target = self.imports[module].get(head)
        if target is None or not target.startswith("rl101"):
            return None
        full = f"{target}.{rest}" if rest else target
        mod, _, name = full.rpartition(".")
        if not self._load(mod):
            mod2, _, name2 = mod.rpartition(".")  # `from rl101 import x` then x.f: x is a module
            if not self._load(full.rpartition(".")[0]):
                return None
            mod, name = mod2, name2
        return f"{mod}.{name}" if name in self.defs.get(mod, {}) else None

    def _unit(self, full: str, depth: int = 2) -> Unit:
        names = [full]
        frontier = [full]
        for _ in range(depth):
            nxt = []
            for f in frontier:
                module, _, name = f.rpartition(".")
                for node in ast.walk(self.defs[module][name]):
                    if isinstance(node, ast.Call):
                        d = _dotted(node.func)
                        r = self._resolve(module, d) if d else None
                        if r and r not in names:
                            names.append(r)
                            nxt.append(r)
            frontier = nxt
        blocks = [(n, self._code(n)) for n in names]
        return Unit(full, blocks, set().union(*(c.hashes for _, c in blocks)))

    def candidates(self, names: list[str]) -> list[str]:
        """The units that the exercise's defined ``names`` correspond to (empty: none does).

        Same name first; else a name that the exercise's extends or abbreviates at an
        underscore (``policy_evaluation_linear`` -> ``policy_evaluation``, ``train_dqn`` ->
        ``dqn``, ``mcts`` -> ``mcts_search``)."""
        short = {u: u.rpartition(".")[2] for u in self.units}
        exact = [u for u in self.units for n in names if short[u] == n]
        if exact:
            return exact
        near = []
        for u, s in short.items():
            if s.startswith("_"):
                continue
            for n in names:
                if n.startswith(s + "_") or n.endswith("_" + s) or s.startswith(n + "_"):
                    near.append(u)
        return near


def _dotted(node) -> str | None:
    if isinstance(node, ast.Name):
        return node.id
    if isinstance(node, ast.Attribute):
        base = _dotted(node.value)
        return f"{base}.{node.attr}" if base else None
    return None


# -- comparing ----------------------------------------------------------------------------------
@dataclass
class Case:
    """One comparison worth reporting: a student's cell against rl101 or another student."""

    grade_id: str
    student: str
    other: str  # "rl101 <module.function>" or the other student's name
    score: float
    tokens: int  # normalised tokens of the student's code that the match covers
    flagged: bool
    spans: list[tuple[int, int]]
    other_blocks: list[tuple[str, str, list[tuple[int, int]]]]  # (title, text, spans)
    text: str = ""

    @property
    def against_reference(self) -> bool:
        return self.other.startswith("rl101 ")


@dataclass
class Report:
    """The outcome of :func:`compare`: every case scored (``cases``, flagged ones first when
    sorted), notes on unreadable submissions (``problems``), and counts for the benchmark."""

    assignment: str
    settings: Settings
    cases: list[Case] = field(default_factory=list)
    problems: list[str] = field(default_factory=list)
    students: int = 0
    cells: int = 0
    pairs_compared: int = 0
    seconds: float = 0.0

    @property
    def flagged(self) -> list[Case]:
        return sorted((c for c in self.cases if c.flagged), key=lambda c: -c.score)

    def lines(self) -> list[str]:
        """One terminal line per flagged case."""
        out = []
        for c in self.flagged:
            who = _printable(c.student)
            what = c.other if c.against_reference else f"student {_printable(c.other)}"
            pair = "" if c.against_reference else " (pair)"
            out.append(f"similarity{pair}: {who} / {c.grade_id} matches {what}: "
                       f"{c.score:.0%} of the code, {c.tokens} tokens")
        return out


def _printable(name: str) -> str:
    """A student's name for the terminal: control characters shown escaped."""
    return "".join(ch if ch.isprintable() else ascii(ch)[1:-1] for ch in name)


def compare(submissions: dict[str, dict[str, str]], *, assignment: str,
            release: list[str], reference: Reference, defined: dict[str, list[str]],
            settings: Settings = Settings(), keep: float = 0.3) -> Report:
    """Score every student's solution cells against rl101 and against each other.

    ``submissions``: student -> grade_id -> cell source; ``release``: the release notebook's
    code cells (their fingerprints are ignored); ``defined``: grade_id -> the names the
    solution defines (from the source notebook), which pick the reference functions;
    ``keep``: cases scoring at least this (besides the flagged ones) are kept in the report.
    """
    t0 = time.perf_counter()
    s = settings
    report = Report(assignment, s, students=len(submissions))
    boiler = set().union(*(fingerprint(r, k=s.k, window=s.window).hashes for r in release)) \
        if release else set()
    by_cell: dict[str, dict[str, Code]] = defaultdict(dict)
    for student, cells in submissions.items():
        for gid, text in cells.items():
            by_cell[gid][student] = fingerprint(text, k=s.k, window=s.window)
            report.cells += 1
    for gid, codes in by_cell.items():
        own = {st: code.hashes - boiler for st, code in codes.items()}
        # -- against rl101
        names = reference.candidates(defined.get(gid, [gid]))
        for st, hs in own.items():
            if not hs:
                continue
            if names:  # the corresponding functions
                counts = Counter({u: len(hs & reference.units[u].hashes) for u in names})
            else:  # none corresponds: every function of the chapter's modules
                counts = Counter(u for h in hs for u in reference.index.get(h, ()))
            if not counts:
                continue
            unit, n = max(counts.items(), key=lambda kv: (kv[1], kv[0]))
            score = n / len(hs)
            if score < keep:
                continue
            common = hs & reference.units[unit].hashes
            tokens = codes[st].covered(common)
            flagged = score >= s.threshold_reference and tokens >= s.min_tokens
            report.cases.append(Case(
                gid, st, f"rl101 {unit}", score, tokens, flagged, codes[st].spans(common),
                [(f"rl101: {name}", code.text, code.spans(common))
                 for name, code in reference.units[unit].blocks],
                text=codes[st].text))
        # -- between students: an inverted index, common fingerprints left out
        index: dict[int, list[str]] = defaultdict(list)
        for st, hs in own.items():
            for h in hs:
                index[h].append(st)
        cap = max(2, s.max_holders)
        shared: Counter = Counter()
        for holders in index.values():
            if 2 <= len(holders) <= cap:
                holders.sort()
                for i, a in enumerate(holders):
                    for b in holders[i + 1:]:
                        shared[a, b] += 1
        report.pairs_compared += len(shared)
        common_prints = {h for h, holders in index.items() if len(holders) > cap}
        for (a, b), n in shared.items():
            ha, hb = own[a] - common_prints, own[b] - common_prints
            small = min(len(ha), len(hb))
            score = n / small if small else 0.0
            if score < keep:
                continue
            common = ha & hb
            # the student whose code is more covered is the one named first
            first, second = (a, b) if len(ha) <= len(hb) else (b, a)
            tokens = min(codes[a].covered(common), codes[b].covered(common))
            flagged = score >= s.threshold_pair and tokens >= s.min_tokens
            report.cases.append(Case(
                gid, first, second, score, tokens, flagged, codes[first].spans(common),
                [(f"student {second}", codes[second].text, codes[second].spans(common))],
                text=codes[first].text))
    report.seconds = time.perf_counter() - t0
    return report


# -- the course's files ------------------------------------------------------------------------
def load_submissions(root: Path, slug: str, *, students: list[str] | None = None):
    """``(submissions, problems)``: student -> grade_id -> solution source, read from
    ``course/submitted/<student>/<slug>/<slug>.ipynb`` with ``course/autograded``'s copy
    filling cells the submission lacks (or replacing a submission that cannot be read);
    ``problems`` names each notebook that could not be read, and it is skipped."""
    course = Path(root) / "course"
    found = sorted({p.parent.name for base in ("submitted", "autograded")
                    for p in (course / base).glob(f"*/{slug}") if p.is_dir()})
    subs, problems = {}, []
    for st in students or found:
        cells: dict[str, str] = {}
        why = []
        for base in ("submitted", "autograded"):
            path = course / base / st / slug / f"{slug}.ipynb"
            if not path.exists():
                continue
            try:
                got = solution_cells(read_cells(path))
            except NotebookError as exc:
                why.append(f"{base}/{st}/{slug}/{slug}.ipynb: {exc}")
                continue
            for gid, text in got.items():
                cells.setdefault(gid, text)
        if cells:
            subs[st] = cells
            problems += [f"{_printable(w)} (the other copy was used)" for w in why]
        elif why:
            problems += [f"{_printable(w)}; skipped" for w in why]
    return subs, problems


def run(slug: str, *, root: Path, settings: Settings | None = None,
        students: list[str] | None = None, html_out: bool = True) -> Report:
    """Compare every submission of assignment ``slug`` and write
    ``course/similarity/<slug>.html``; returns the :class:`Report`."""
    from rl101.instructor.chapters import by_slug

    root = Path(root)
    chapter = by_slug(slug)
    s = settings or load_settings(root)
    source = root / "course" / "source" / slug / f"{slug}.ipynb"
    if not source.exists():
        raise SystemExit(f"rl101 similarity: no assignment {slug!r} in {source.parent.parent}")
    defined = {gid: defined_names(text) for gid, text in
               solution_cells(read_cells(source)).items()}
    subs, problems = load_submissions(root, slug, students=students)
    reference = Reference(chapter.modules, k=s.k, window=s.window)
    report = compare(subs, assignment=slug, release=release_code(root, slug),
                     reference=reference, defined=defined, settings=s)
    report.problems = problems
    if html_out:
        out = root / "course" / "similarity" / f"{slug}.html"
        out.parent.mkdir(parents=True, exist_ok=True)
        out.write_text(to_html(report), encoding="utf-8")
    return report


# -- the HTML report ------------------------------------------------------------------------------
def _highlight(text: str, spans: list[tuple[int, int]]) -> str:
    out, pos = [], 0
    for a, b in spans:
        out.append(html.escape(text[pos:a]))
        out.append("<mark>" + html.escape(text[a:b]) + "</mark>")
        pos = b
    out.append(html.escape(text[pos:]))
    return "".join(out)


_CSS = """body{font-family:sans-serif;margin:1.5em}table{border-collapse:collapse}
td,th{border:1px solid #ccc;padding:.2em .6em}th{cursor:pointer;background:#eee}
.flag{background:#fdd}.side{display:flex;gap:1em}.side>div{flex:1;min-width:0}
pre{background:#f7f7f7;padding:.5em;overflow-x:auto;font-size:85%}mark{background:#fc6}"""
_JS = """function sortBy(n){const t=document.getElementById('cases'),b=t.tBodies[0],
r=[...b.rows],num=n>=3,d=t.dataset.col==n?-1*(t.dataset.dir||1):(num?-1:1);
r.sort((x,y)=>{let a=x.cells[n].dataset.v||x.cells[n].textContent,
c=y.cells[n].dataset.v||y.cells[n].textContent;if(num){a=+a;c=+c}
return a<c?-d:a>c?d:0});r.forEach(x=>b.appendChild(x));t.dataset.col=n;t.dataset.dir=d}"""


def to_html(report: Report) -> str:
    """The report as one self-contained HTML page; every student-written text is escaped."""
    e = html.escape
    s = report.settings
    cases = sorted(report.cases, key=lambda c: (not c.flagged, -c.score))
    rows, details = [], []
    for i, c in enumerate(cases):
        other = c.other if c.against_reference else f"student {c.other}"
        rows.append(
            f'<tr class="{"flag" if c.flagged else ""}"><td>{e(c.student)}</td>'
            f"<td>{e(c.grade_id)}</td><td>{e(other)}</td>"
            f'<td data-v="{c.score:.4f}"><a href="#case{i}">{c.score:.0%}</a></td>'
            f"<td>{c.tokens}</td><td>{'yes' if c.flagged else 'no'}</td></tr>")
        right = "".join(f"<h4>{e(title)}</h4><pre>{_highlight(text, spans)}</pre>"
                        for title, text, spans in c.other_blocks)
        details.append(
            f'<section id="case{i}"><h3>{e(c.student)} / {e(c.grade_id)} vs {e(other)}: '
            f"{c.score:.0%}, {c.tokens} tokens{' (flagged)' if c.flagged else ''}</h3>"
            f'<div class="side"><div><h4>student {e(c.student)}</h4>'
            f"<pre>{_highlight(c.text, c.spans)}</pre></div><div>{right}</div></div></section>")
    problems = "".join(f"<li>{e(p)}</li>" for p in report.problems)
    return f"""<!DOCTYPE html>
<html lang="en"><head><meta charset="utf-8">
<meta http-equiv="Content-Security-Policy"
 content="default-src 'none'; style-src 'unsafe-inline'; script-src 'unsafe-inline'">
<title>Similarity: {e(report.assignment)}</title><style>{_CSS}</style><script>{_JS}</script></head>
<body><h1>Similarity report: {e(report.assignment)}</h1>
<p>{report.students} students, {report.cells} solution cells, {report.pairs_compared} pairs
sharing a fingerprint. Flagged: against rl101 at {s.threshold_reference:.0%}, between students
at {s.threshold_pair:.0%}, each with at least {s.min_tokens} matching tokens
(<code>course/similarity.toml</code>). A flag is a prompt to look, not a verdict: highlighted
code is what matches after identifiers, literals, comments and layout are normalised away;
code in the release notebook is ignored.</p>
{f"<h2>Notebooks that could not be read</h2><ul>{problems}</ul>" if problems else ""}
<table id="cases"><thead><tr><th onclick="sortBy(0)">student</th><th onclick="sortBy(1)">cell</th>
<th onclick="sortBy(2)">matches</th><th onclick="sortBy(3)">score</th>
<th onclick="sortBy(4)">tokens</th><th onclick="sortBy(5)">flagged</th></tr></thead>
<tbody>{"".join(rows)}</tbody></table>
{"".join(details)}
</body></html>
"""


def main(argv: list[str] | None = None) -> int:
    """``python -m rl101.instructor.similarity NN-slug`` (the same as ``rl101 similarity``)."""
    import argparse

    from rl101.instructor.pipeline import repo_root

    p = argparse.ArgumentParser(prog="rl101 similarity", description=__doc__.split("\n")[0])
    p.add_argument("assignment")
    p.add_argument("--student", action="append", help="only these students (repeatable)")
    args = p.parse_args(argv)
    return report_command(args.assignment, root=repo_root(), students=args.student)


def report_command(slug: str, *, root: Path, students: list[str] | None = None) -> int:
    """What ``rl101 similarity`` prints: problems, one line per flagged case, a total."""
    try:
        settings = load_settings(root)
    except ValueError as exc:
        raise SystemExit(f"rl101 similarity: {exc}") from None
    try:
        report = run(slug, root=root, settings=settings, students=students)
    except KeyError as exc:
        raise SystemExit(f"rl101 similarity: {exc.args[0]}") from None
    for p in report.problems:
        print(f"similarity: cannot read {p}")
    for line in report.lines():
        print(line)
    print(f"{len(report.flagged)} flagged of {report.students} students; report in "
          f"course/similarity/{slug}.html")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
