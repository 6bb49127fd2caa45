"""What the grading kernel sees of ``rl101``: the scaffolding, not the reference implementations.

The sandboxed kernel that runs a student's cells must not be able to call the functions it is
graded against (``return rl101.dp.policy_evaluation(...)``), however it reaches them: an
import under another name, ``importlib``, a saved code object, a module re-executed from its
file. Guards inside the kernel can all be undone from inside it, so the kernel gets a copy of
the package in which those functions do not exist: :func:`ensure_view` writes it once per
version of the sources (under :func:`cache_root`, keyed by a hash of the files), and the
sandbox mounts it read-only at the path where the package lives (:mod:`rl101.instructor.sandbox`).

In the copy:

* ``rl101.instructor`` and ``rl101.bench`` are absent;
* in every reference module (:data:`WITHHELD_MODULES`: the algorithms the exercises ask for),
  the body of every function and method is replaced by a ``raise`` that names it, so that
  ``import rl101.dp`` and the modules' classes, constants and named tuples (``Solution``,
  ``Learned``, ``Trained``, history dtypes) still import, but no algorithm runs;
* everything else (``rl101.mdp``, ``rl101.envs``, ``rl101.grading``, ``rl101.plots``,
  ``rl101.schedules``, ``rl101.testing``, ...) is the same file: the scaffolding the notebooks'
  set-up cells and solutions use, except the functions a chapter's registry row names in
  ``withheld`` (scaffolding that answers one of its exercises: chapter 2 asks for
  ``bellman_matrices``, which ``MDP.policy_matrix`` computes); the launcher knows the chapter
  from the kernel's working directory (nbgrader runs it in ``.../<student>/<NN-slug>``).

A student can still paste the public source into a solution cell: that is the similarity
report's business (``rl101 similarity``), not the grader's.
"""

from __future__ import annotations

import ast
import hashlib
import os
import shutil
import tempfile
from pathlib import Path

#: the modules whose functions the grading kernel does not get (the exercises' references)
WITHHELD_MODULES = ("dp", "lp", "mc", "td", "control", "traces", "_modelfree", "_units", "fa",
                    "dqn", "pg", "ac", "alphazero", "_deep")
#: sub-packages the kernel never gets
ABSENT = ("instructor", "bench")
#: functions kept in withheld modules because a module needs them while it is imported
KEEP: dict[str, set[str]] = {}
_VERSION = "1"  # bump when the transformation changes


def package_dir() -> Path:
    import rl101

    return Path(rl101.__path__[0]).resolve()


def cache_root() -> Path:
    base = os.environ.get("RL101_KERNEL_VIEW_CACHE") or os.path.join(
        tempfile.gettempdir(), f"rl101-kernel-view-{os.getuid()}")
    return Path(base)


def _sources(pkg: Path):
    for path in sorted(pkg.rglob("*")):
        rel = path.relative_to(pkg)
        if rel.parts and rel.parts[0] in ABSENT:
            continue
        if "__pycache__" in rel.parts or not path.is_file():
            continue
        yield rel, path


def _key(pkg: Path) -> str:
    h = hashlib.sha256(_VERSION.encode())
    for rel, path in _sources(pkg):
        st = path.stat()
        h.update(f"{rel}\0{st.st_size}\0{st.st_mtime_ns}\n".encode())
    return h.hexdigest()[:20]


class _Withhold(ast.NodeTransformer):
    """Replace function bodies: all but ``keep``, or, given ``only``, just those."""

    def __init__(self, module: str, keep: set[str], only: set[str] | None = None):
        self.module = module
        self.keep = keep
        self.only = only
        self.scope: list[str] = []

    def _stub(self, node):
        qual = ".".join([*self.scope, node.name])
        if qual in self.keep or (self.only is not None and qual not in self.only):
            return node
        doc = ast.get_docstring(node, clean=False)
        body: list[ast.stmt] = [ast.Expr(ast.Constant(doc))] if doc is not None else []
        message = (f"{self.module}.{qual} is not available while your notebook is graded: the "
                   "exercises ask for your own code")
        body.append(ast.Raise(exc=ast.Call(func=ast.Name("NotImplementedError", ast.Load()),
                                           args=[ast.Constant(message)], keywords=[]),
                              cause=None))
        node.body = body
        return node

    def visit_FunctionDef(self, node):  # noqa: N802 - ast API
        return self._stub(node)

    visit_AsyncFunctionDef = visit_FunctionDef  # noqa: N815

    def visit_ClassDef(self, node):  # noqa: N802
        self.scope.append(node.name)
        self.generic_visit(node)
        self.scope.pop()
        return node


def withhold(source: str, module: str, keep: set[str] | frozenset = frozenset(),
             only: set[str] | None = None) -> str:
    """``source`` with every function and method body (or only those named in ``only``)
    replaced by a ``raise`` naming it."""
    tree = _Withhold(module, set(keep), only).visit(ast.parse(source))
    return ast.unparse(ast.fix_missing_locations(tree)) + "\n"


def _withheld(name: str) -> bool:
    """A module of a withheld module or package (``fa`` and ``fa.features`` alike)."""
    return any(name == m or name.startswith(m + ".") for m in WITHHELD_MODULES)


def _extra(names) -> dict[str, set[str]]:
    """``("rl101.mdp:MDP.backup", ...)`` as {module without "rl101.": {qualnames}}."""
    out: dict[str, set[str]] = {}
    for item in names:
        module, sep, qual = item.partition(":")
        if not sep or not module.startswith("rl101.") or not qual:
            raise ValueError(f"withheld name {item!r}: expected 'rl101.module:Qual.name'")
        out.setdefault(module.removeprefix("rl101."), set()).add(qual)
    return out


def build(pkg: Path, dest: Path, extra=()) -> None:
    """Write the kernel's copy of the package ``pkg`` into ``dest`` (a new directory);
    ``extra``: scaffolding functions withheld too (``"rl101.module:Qual.name"``)."""
    dest.mkdir(parents=True)
    more = _extra(extra)
    for rel, path in _sources(pkg):
        out = dest / rel
        out.parent.mkdir(parents=True, exist_ok=True)
        name = rel.with_suffix("").as_posix().replace("/", ".").removesuffix(".__init__")
        if rel.suffix == ".py" and (_withheld(name) or name in more):
            source = path.read_text(encoding="utf-8")
            if _withheld(name):
                text = withhold(source, f"rl101.{name}", KEEP.get(name, set()))
            else:
                text = withhold(source, f"rl101.{name}", only=more[name])
            out.write_text(text, encoding="utf-8")
            shutil.copystat(path, out)
        else:
            shutil.copy2(path, out)
    import compileall

    compileall.compile_dir(str(dest), quiet=2, workers=1)


def chapter_withheld(cwd: str | os.PathLike) -> tuple[str, ...]:
    """The chapter's own withheld scaffolding (:attr:`Chapter.withheld`) when ``cwd`` is a
    submission's folder (``.../<student>/<NN-slug>``, where nbgrader runs its kernel)."""
    from rl101.instructor.chapters import CHAPTERS

    name = Path(cwd).name
    return next((c.withheld for c in CHAPTERS if c.slug == name), ())


def ensure_view(pkg: Path | None = None, extra=()) -> Path:
    """The kernel's copy of ``rl101`` for the current sources (built if needed): a directory
    named ``rl101`` to mount where the package lives; ``extra`` as for :func:`build`."""
    pkg = (pkg or package_dir()).resolve()
    root = cache_root()
    extra = tuple(sorted(set(extra)))
    key = _key(pkg) if not extra else _key(pkg) + "-" + hashlib.sha256(
        "\n".join(extra).encode()).hexdigest()[:10]
    final = root / key / "rl101"
    if (final / "__init__.py").exists():
        return final
    root.mkdir(parents=True, exist_ok=True, mode=0o700)
    work = Path(tempfile.mkdtemp(prefix=".build-", dir=root))
    try:
        build(pkg, work / "rl101", extra)
        final.parent.mkdir(parents=True, exist_ok=True)
        try:
            os.rename(work / "rl101", final)
        except OSError:  # another launcher built it first
            if not (final / "__init__.py").exists():
                raise
    finally:
        shutil.rmtree(work, ignore_errors=True)
    return final
