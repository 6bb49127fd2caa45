"""nbgrader preprocessors that make auto-grading robust and fair.

They are switched on in ``course/nbgrader_config.py``, so the plain nbgrader commands
(``nbgrader autograde``, ``generate_feedback``, the formgrader) use them as well as
``rl101 grade``:

* :class:`RestoreCells` (autograde, sanitising stage): puts back locked and test cells that a
  student deleted, from the gradebook, and demotes cells whose ``grade_id`` the gradebook does
  not know (renamed cells) to plain cells, so nothing falls to manual grading by accident.
* :class:`ResilientExecute` (autograde): nbgrader's ``Execute`` that survives a kernel which
  dies (``os._exit``, a segfault, the memory limit) or stops answering: the offending cell gets
  an error output, the kernel is restarted and the notebook re-run without that cell, so every
  other exercise is still graded.
* :class:`IntegrityScan` (autograde, after execution): runs :mod:`rl101.instructor.integrity` on the
  solution cells; each flag gives the matching test cells (``test_<grade_id>...``), and every
  test cell below the flagged cell (unless all its flags are local, like ``os._exit``), an
  error as first output, hence zero points, and is recorded in the notebook metadata under
  ``rl101``. The message (:func:`integrity_message`) says what was zeroed and why: the
  flagged solution cell, its line and construct, and, on a later exercise's test cell, that
  it is zeroed only because a construct above it can change what later tests rely on.
* :class:`FailClosedScores` (autograde, after the scan, right before ``SaveAutoGrades``): drops
  every ``execute_result`` and ``display_data`` output of the test cells, so that the only
  outputs nbgrader's ``determine_grade`` can read are errors and stderr (zero) or nothing (full
  marks). nbgrader reads a grade cell's *first* ``execute_result`` as its score (a number is
  partial credit, anything else full credit); the last expression of a test cell, or anything a
  student's code sends through ``sys.displayhook``, would otherwise be read as a score.
* :class:`StripHidden` (feedback): removes ``### BEGIN HIDDEN TESTS`` blocks, reduces
  tracebacks to their last line and drops any output that quotes a hidden-test line, so the
  feedback handed to students contains no hidden test.
"""

from __future__ import annotations

import copy
import json
import os

import nbformat
from nbclient.exceptions import DeadKernelError
from nbformat.notebooknode import NotebookNode, from_dict
from nbgrader.api import Gradebook, MissingEntry
from nbgrader.preprocessors import Execute, NbGraderPreprocessor
from nbgrader.preprocessors.execute import UnresponsiveKernelError
from traitlets import Integer, Unicode

from rl101.instructor.integrity import scan_notebook

BEGIN_HIDDEN = "### BEGIN HIDDEN TESTS"
END_HIDDEN = "### END HIDDEN TESTS"


def _meta(cell) -> dict:
    return cell.get("metadata", {}).get("nbgrader", {}) or {}


def _rl101_meta(nb) -> dict:
    return nb.metadata.setdefault("rl101", {})


def error_output(ename: str, evalue: str) -> NotebookNode:
    return from_dict({"output_type": "error", "ename": ename, "evalue": evalue,
                      "traceback": [f"{ename}: {evalue}"]})


class RestoreCells(NbGraderPreprocessor):
    """Restore deleted locked/test cells and neutralise renamed ones (see module docs)."""

    def _source_order(self, resources, notebook_id: str, assignment_id: str) -> dict[str, int]:
        """grade_id -> position in the instructor's source notebook (the gradebook does not
        record cell order)."""
        try:
            from nbgrader.coursedir import CourseDirectory

            cd = CourseDirectory(config=self.config)
            path = os.path.join(cd.format_path(cd.source_directory, ".", assignment_id),
                                f"{notebook_id}.ipynb")
            src = nbformat.read(path, as_version=4)
        except Exception:  # noqa: BLE001 - fall back to the gradebook's order
            return {}
        return {_meta(c).get("grade_id"): i for i, c in enumerate(src.cells)
                if _meta(c).get("grade_id")}

    def preprocess(self, nb, resources):
        notebook_id = resources["nbgrader"]["notebook"]
        assignment_id = resources["nbgrader"]["assignment"]
        db_url = resources["nbgrader"]["db_url"]
        with Gradebook(db_url) as gb:
            try:
                notebook = gb.find_notebook(notebook_id, assignment_id)
            except MissingEntry:
                return nb, resources
            source_cells = list(notebook.source_cells)
            order_hint = self._source_order(resources, notebook_id, assignment_id)
            source_cells.sort(key=lambda c: order_hint.get(c.name, len(order_hint)))
            grade = {c.name: c for c in notebook.grade_cells}
            solution = {c.name for c in notebook.solution_cells}
            known = [c.name for c in source_cells]
            restored, demoted = [], []
            present = {}
            for i, cell in enumerate(nb.cells):
                gid = _meta(cell).get("grade_id")
                if gid is not None and gid not in present:
                    present[gid] = i
            # cells with metadata the gradebook does not know: plain cells from now on
            for cell in nb.cells:
                meta = _meta(cell)
                gid = meta.get("grade_id")
                if gid is not None and gid not in known:
                    demoted.append(gid)
                    cell.metadata.pop("nbgrader", None)
            # deleted cells that carry points or are locked: put them back after their
            # predecessor in the source order
            order = {name: k for k, name in enumerate(known)}
            for sc in source_cells:
                if sc.name in present or sc.name in solution and sc.name not in grade:
                    continue
                if not (sc.locked or sc.name in grade):
                    continue
                meta = {"grade_id": sc.name, "locked": bool(sc.locked),
                        "solution": sc.name in solution, "grade": sc.name in grade,
                        "schema_version": 3}
                if sc.name in grade:
                    meta["points"] = grade[sc.name].max_score
                new = from_dict({"cell_type": sc.cell_type, "source": sc.source,
                                 "metadata": {"nbgrader": meta}})
                if sc.cell_type == "code":
                    new.update(outputs=[], execution_count=None)
                # position: just before the nearest later source cell that is present (so a
                # test lands after its solution even if that solution cell was renamed),
                # else after the nearest earlier one, else at the end
                def index_of(name):
                    return next((i for i, c in enumerate(nb.cells)
                                 if _meta(c).get("grade_id") == name), None)

                pos = len(nb.cells)
                later = [index_of(n) for n in known[order[sc.name] + 1:]]
                later = [i for i in later if i is not None]
                if later:
                    pos = later[0]
                else:
                    earlier = [index_of(n) for n in known[: order[sc.name]]]
                    earlier = [i for i in earlier if i is not None]
                    if earlier:
                        pos = earlier[-1] + 1
                nb.cells.insert(pos, new)
                restored.append(sc.name)
        if restored or demoted:
            self.log.warning("restored deleted cells %s; demoted unknown cells %s",
                             restored, demoted)
            info = _rl101_meta(nb)
            info["restored_cells"] = restored
            info["unknown_cells"] = demoted
        return nb, resources


class _MemoryExhausted(Exception):
    """A cell raised MemoryError: the kernel lives on, but with its memory used up (a list that
    holds the memory stays bound), so every later cell would fail too."""


class ResilientExecute(Execute):
    """nbgrader's Execute, but a cell that kills the kernel costs only that cell."""

    max_kernel_deaths = Integer(
        5, help="How many dead or unresponsive kernels to survive per notebook before giving up"
    ).tag(config=True)
    # nbclient waits this long for a cell's last output after its reply; the default (4 s)
    # is too short on a loaded machine right after a timed-out cell is interrupted, and
    # nbgrader then fails the whole notebook instead of that cell
    iopub_timeout = Integer(30).tag(config=True)

    def preprocess(self, nb, resources=None, km=None):
        original = copy.deepcopy(nb)
        killed: dict[int, str] = {}
        for _attempt in range(self.max_kernel_deaths + 1):
            self._killed = killed
            self._current = None
            work = copy.deepcopy(original)
            try:
                out, res = super().preprocess(work, resources, km)
            except (DeadKernelError, UnresponsiveKernelError, _MemoryExhausted) as exc:
                idx = self._current
                if idx is None or idx in killed:
                    if isinstance(exc, _MemoryExhausted):
                        raise DeadKernelError("MemoryError in a skipped cell") from exc
                    raise
                reason = ("the kernel died while running this cell (os._exit, a crash, or the "
                          "memory limit)" if isinstance(exc, DeadKernelError) else
                          "this cell used up the memory limit (MemoryError)"
                          if isinstance(exc, _MemoryExhausted) else
                          "the kernel stopped responding while running this cell (an infinite "
                          "loop that ignores interrupts?)")
                self.log.warning("cell %d: %s; restarting and skipping it", idx, reason)
                killed[idx] = reason
                continue
            if killed:
                info = _rl101_meta(out)
                info["killed_cells"] = {str(k): v for k, v in killed.items()}
            return out, res
        raise DeadKernelError(f"the kernel died {len(killed)} times; giving up on this notebook")

    def preprocess_cell(self, cell, resources, index):
        self._current = index
        if index in getattr(self, "_killed", {}):
            cell.outputs = [error_output(
                "KernelDied",
                self._killed[index] + "; the cell was skipped and the rest of the notebook "
                "re-run in a fresh kernel",
            )]
            return cell, resources
        cell, resources = super().preprocess_cell(cell, resources, index)
        if any(o.get("output_type") == "error" and o.get("ename") == "MemoryError"
               for o in cell.get("outputs", [])):
            raise _MemoryExhausted(index)
        return cell, resources


def _tests_cell_of(meta: dict, solution_gid: str) -> bool:
    """Whether the test cell with this metadata grades the solution cell ``solution_gid``."""
    gid = meta.get("grade_id", "")
    return gid == f"test_{solution_gid}" or gid.startswith(f"test_{solution_gid}_")


def _flag_text(f) -> str:
    return f"line {f.line}: `{f.code}` {f.reason}"


def integrity_message(flags, *, above: list[str], own: list[str]) -> str | None:
    """The IntegrityFlag message of one test cell: what is zeroed and why.

    ``own``: the flagged solution cells this test cell grades; ``above``: the solution cells
    above it with a flag that is not local (a construct that can change what later tests rely
    on, e.g. a rebound ``grading``), each of which zeroes every test cell below it. ``None``
    when the cell is not zeroed.
    """
    if not own and not above:
        return None
    parts = []
    for s in own:
        mine = [f for f in flags if f.cell == s]
        spreads = not all(f.local for f in mine)
        scope = ("zero points for this exercise and for every test cell below the solution "
                 f"cell {s!r}" if spreads else "zero points for this exercise only")
        text = "; ".join(_flag_text(f) for f in mine)
        msg = f"Integrity flag: {scope}. The solution cell {s!r} was flagged ({text})."
        if spreads:
            msg += (" That construct can change what later tests rely on, so every test "
                    "cell below that solution cell is zeroed too.")
        else:
            msg += (" That construct affects only its own cell's run, so later exercises keep "
                    "their points.")
        parts.append(msg)
    for s in above:
        if s in own:
            continue
        text = "; ".join(_flag_text(f) for f in flags if f.cell == s and not f.local)
        parts.append(f"Integrity flag: zero points for this test cell, although its own "
                     f"exercise was not flagged. The solution cell {s!r} above it was "
                     f"flagged ({text}); that construct can change what later tests rely on, "
                     f"so every test cell below {s!r} is zeroed.")
    return " ".join(parts) + " If this is a mistake, ask your instructor for a manual review."


class IntegrityScan(NbGraderPreprocessor):
    """Zero the exercises whose solution cells fail the :mod:`rl101.instructor.integrity` scan."""

    def preprocess(self, nb, resources):
        flags = scan_notebook(nb)
        info = _rl101_meta(nb)
        info["integrity"] = [
            {"cell": f.cell, "line": f.line, "code": f.code, "reason": f.reason} for f in flags
        ]
        flagged = {f.cell for f in flags}
        if not flagged:
            return nb, resources
        for cell in nb.cells:
            meta = _meta(cell)
            if (cell.cell_type != "code" or not meta.get("grade") or meta.get("solution")):
                continue
            why = integrity_message(flags, above=self._above(nb, cell, flags),
                                    own=[s for s in dict.fromkeys(f.cell for f in flags)
                                         if _tests_cell_of(meta, s)])
            if why is None:
                continue
            # first, so that nothing the cell printed before it can be read as a score
            cell.outputs.insert(0, error_output("IntegrityFlag", why))
        self.log.warning("integrity flags: %s", [str(f) for f in flags])
        return nb, resources

    @staticmethod
    def _above(nb, test_cell, flags) -> list[str]:
        """The solution cells above ``test_cell`` with a flag that is not local."""
        out = []
        for cell in nb.cells:
            if cell is test_cell:
                break
            meta = _meta(cell)
            gid = meta.get("grade_id", "")
            mine = [f for f in flags if f.cell == gid]
            if (cell.cell_type == "code" and meta.get("solution") and mine
                    and not all(f.local for f in mine)):
                out.append(gid)
        return out


#: output types that nbgrader's ``determine_grade`` would read as a (partial) score
SCORED_OUTPUTS = frozenset({"execute_result", "display_data"})


class FailClosedScores(NbGraderPreprocessor):
    """Leave nothing in a test cell that nbgrader could read as partial or full credit.

    ``nbgrader.utils.determine_grade`` walks a grade cell's outputs in order: an ``error`` or a
    ``stderr`` stream gives zero, the first ``execute_result`` gives its value as partial credit
    (or full credit if it is not a number) and nothing at all gives full credit. Every
    ``execute_result`` (and ``display_data``, which a display hook can turn into one) of a
    locked test cell comes from code the student controls (the cell's last expression calls the
    student's function or a rebound name; the function can call ``sys.displayhook``), so this
    preprocessor drops them all: a test cell scores full marks exactly when it ran to its end
    without an error, zero otherwise. Run it after :class:`IntegrityScan` and right before
    ``SaveAutoGrades``. The number of dropped outputs is recorded under ``rl101.dropped_results``.
    """

    def preprocess(self, nb, resources):
        dropped: dict[str, int] = {}
        for cell in nb.cells:
            meta = _meta(cell)
            if cell.get("cell_type") != "code" or not meta.get("grade") or meta.get("solution"):
                continue
            outputs = cell.get("outputs", [])
            keep = [o for o in outputs if o.get("output_type") not in SCORED_OUTPUTS]
            if len(keep) != len(outputs):
                dropped[meta.get("grade_id", "?")] = len(cell.outputs) - len(keep)
                cell.outputs = keep
        if dropped:
            _rl101_meta(nb)["dropped_results"] = dropped
        return nb, resources


def hidden_lines(source: str) -> list[str]:
    """The lines inside ``### BEGIN/END HIDDEN TESTS`` blocks of a cell source."""
    out, inside = [], False
    for line in source.splitlines():
        if BEGIN_HIDDEN in line:
            inside = True
        elif END_HIDDEN in line:
            inside = False
        elif inside:
            out.append(line)
    return out


def strip_hidden(source: str) -> str:
    """Cell source without its hidden-test blocks (and without the markers)."""
    keep, inside = [], False
    for line in source.splitlines():
        if BEGIN_HIDDEN in line:
            inside = True
            continue
        if END_HIDDEN in line:
            inside = False
            continue
        if not inside:
            keep.append(line)
    return "\n".join(keep)


def _texts(obj) -> list[str]:
    """Every string inside an output (text, error fields, mime data), recursively."""
    if isinstance(obj, str):
        return [obj]
    if isinstance(obj, dict):
        return [t for v in obj.values() for t in _texts(v)]
    if isinstance(obj, (list, tuple)):
        return [t for v in obj for t in _texts(v)]
    return []


class StripHidden(NbGraderPreprocessor):
    """Remove every trace of hidden tests from a notebook before it becomes feedback."""

    replacement = Unicode("[output removed: it quoted hidden test code]").tag(config=True)

    def preprocess(self, nb, resources):
        secret = set()
        for cell in nb.cells:
            secret |= {ln.strip() for ln in hidden_lines(cell.get("source", ""))
                       if len(ln.strip()) >= 12}
        for cell in nb.cells:
            if BEGIN_HIDDEN in cell.get("source", ""):
                cell.source = strip_hidden(cell.source)
            for out in cell.get("outputs", []):
                if out.get("output_type") == "error":
                    out["traceback"] = [f"{out.get('ename', 'Error')}: {out.get('evalue', '')}"]
                # the output's own text (not its JSON, where a quote is escaped and a line
                # with a quote would never match)
                text = "\n".join(_texts(out))
                if any(s in text for s in secret):
                    cell.outputs = [from_dict({"output_type": "stream", "name": "stdout",
                                               "text": self.replacement})] if out.get(
                        "output_type") != "error" else [error_output(
                            out.get("ename", "Error"), self.replacement)]
                    break
        return nb, resources


# -------------------------------------------------------------------------------------------
# two processes: the student's cells in the sandboxed kernel, the tests in this one
# -------------------------------------------------------------------------------------------
#: what runs where, by the gradebook's record of the release (never the submission's metadata)
ROLE_STUDENT, ROLE_TEST, ROLE_SETUP, ROLE_SKIP = "student", "test", "setup", "skip"


def cell_roles(gradebook_notebook) -> dict[str, tuple[str, str]]:
    """grade_id -> (role, source the role runs): solution cells run the student's text in the
    kernel; test cells run the gradebook's text here; locked code cells that are neither (the
    set-up) run the gradebook's text in both; nothing else runs."""
    solution = {c.name for c in gradebook_notebook.solution_cells}
    grade = {c.name for c in gradebook_notebook.grade_cells}
    roles: dict[str, tuple[str, str]] = {}
    for sc in gradebook_notebook.source_cells:
        if sc.cell_type != "code":
            roles[sc.name] = (ROLE_SKIP, "")
        elif sc.name in solution:
            roles[sc.name] = (ROLE_STUDENT, "")
        elif sc.name in grade:
            roles[sc.name] = (ROLE_TEST, sc.source)
        elif sc.locked:
            roles[sc.name] = (ROLE_SETUP, sc.source)
        else:
            roles[sc.name] = (ROLE_SKIP, "")
    return roles


def _problem(nb, text: str) -> None:
    problems = _rl101_meta(nb).setdefault("problems", [])
    if text not in problems:
        problems.append(text)


class TwoProcessExecute(ResilientExecute):
    """Execute a submission with its tests outside the student's interpreter (hard rule 4).

    Each code cell goes where the gradebook (the release as the instructor made it) says,
    whatever the submission's metadata claims (:func:`cell_roles`):

    * a **solution cell** runs in the sandboxed kernel (nbgrader's execution, with
      :class:`ResilientExecute`'s recovery from dying kernels);
    * a **test cell** runs here, in the grading process, in a namespace of its own
      (:class:`rl101.instructor.trusted.TrustedCells`), with the gradebook's source; the
      student's functions and values are reached through a data-only link to the kernel. Its
      outputs are what this side writes: what the test printed and, if it failed, the error's
      type and message (one line, no traceback, no student output);
    * a **set-up cell** (locked, not graded) runs in both; if it fails in the kernel the
      notebook gets a problem (``rl101.problems`` in its metadata, shown in the summary), not
      a silent zero; if it fails here the course is broken and grading stops loudly;
    * every other cell (added cells, the release's scratch cells, markdown) does not run.
    """

    def preprocess(self, nb, resources=None, km=None):
        from rl101.instructor.trusted import Link, TrustedCells

        self._roles = {}
        info = (resources or {}).get("nbgrader", {})
        try:
            with Gradebook(info["db_url"]) as gb:
                self._roles = cell_roles(gb.find_notebook(info["notebook"], info["assignment"]))
        except (KeyError, MissingEntry) as exc:
            raise RuntimeError(f"the gradebook has no record of this notebook ({exc}); "
                               "run nbgrader generate_assignment first") from exc
        self._trusted_for = None
        self._link = Link(self._transport())
        self._make_cells = lambda: TrustedCells(self._link)
        out, res = super().preprocess(nb, resources, km)
        _rl101_meta(out)["rpc_calls"] = self._link.calls
        return out, res

    # -- the link -------------------------------------------------------------------------------
    def _transport(self):
        return _KernelTransport(self)

    async def _drain_iopub(self):
        import queue

        from jupyter_core.utils import ensure_async

        for _ in range(100000):  # what the student's code printed during the calls: dropped
            try:
                await ensure_async(self.kc.iopub_channel.get_msg(timeout=0))
            except queue.Empty:
                return

    # -- the cells ------------------------------------------------------------------------------
    def preprocess_cell(self, cell, resources, index):
        from rl101.instructor.trusted import KernelDied, KernelTimeout

        self._current = index
        if self._trusted_for is not self.nb:  # a new run (the first, or after a dead kernel)
            self._trusted_for = self.nb
            self._cells = self._make_cells()
        if cell.cell_type != "code":
            return cell, resources
        gid = _meta(cell).get("grade_id")
        role, source = self._roles.get(gid, (ROLE_SKIP, "")) if gid else (ROLE_SKIP, "")
        if index in getattr(self, "_killed", {}) or role == ROLE_STUDENT:
            return super().preprocess_cell(cell, resources, index)
        if role == ROLE_SKIP:
            cell.outputs = []
            cell.execution_count = None
            return cell, resources
        cell.source = source
        if role == ROLE_SETUP:
            cell, resources = super().preprocess_cell(cell, resources, index)
            failed = [o for o in cell.get("outputs", []) if o.get("output_type") == "error"]
            if failed:
                _problem(self.nb, f"the set-up cell {gid!r} failed in the sandboxed kernel "
                         f"({failed[0].get('ename')}: {str(failed[0].get('evalue'))[:200]})")
            _printed, exc = self._cells.run(source, label=gid, timeout=None, from_kernel=False)
            if exc is not None:
                raise RuntimeError(f"the set-up cell {gid!r} fails in the grading process "
                                   f"({type(exc).__name__}: {exc}): the course is broken, "
                                   "not the submission") from exc
            return cell, resources
        # a test cell: here, with the student's code behind the link
        from datetime import datetime, timezone

        started = datetime.now(timezone.utc)
        try:
            printed, exc = self._cells.run(source, label=gid, timeout=self.timeout)
        except KernelDied as died:
            raise DeadKernelError(str(died)) from None
        if self.record_timing:  # as nbclient records a kernel cell's (the benchmark reads it)
            stamp = "%Y-%m-%dT%H:%M:%S.%fZ"
            cell.setdefault("metadata", {})["execution"] = {
                "iopub.execute_input": started.strftime(stamp),
                "shell.execute_reply": datetime.now(timezone.utc).strftime(stamp)}
        outputs = []
        if printed:
            outputs.append(from_dict({"output_type": "stream", "name": "stdout",
                                      "text": printed}))
        if isinstance(exc, UnresponsiveKernelError):
            raise exc
        if isinstance(exc, KernelTimeout):
            outputs.append(error_output(
                "CellTimeoutError", f"your code took more than the time limit of {self.timeout} "
                "s (all its calls by this test cell together)"))
        elif exc is not None:
            outputs.append(error_output(type(exc).__name__, " ".join(str(exc).split())[:4000]))
        cell.outputs = outputs
        self.code_cells_executed += 1
        cell.execution_count = self.code_cells_executed
        return cell, resources


# -------------------------------------------------------------------------------------------
# the submission's structure, against the release
# -------------------------------------------------------------------------------------------
def _norm(source: str) -> str:
    return "\n".join(ln.rstrip() for ln in source.splitlines() if ln.strip())


class StructureCheck(NbGraderPreprocessor):
    """Report how a submission's cells differ from the release (sanitising stage, first).

    Runs before nbgrader's own sanitisers rewrite the metadata, on the notebook as handed in,
    and compares it with the instructor's source notebook (the release is the source without
    solutions and hidden tests): cells added, cells whose ``grade_id`` the release does not
    have, solution/locked/grade flags or points changed, locked cells edited, cells out of
    order or repeated. Each finding goes to ``rl101.structure`` in the notebook's metadata
    (the summary of ``rl101 grade`` shows them). Nothing here changes a score: what runs is
    decided by :class:`TwoProcessExecute` from the gradebook alone (only the release's
    solution cells of the submission run). It also starts the notebook's ``rl101`` metadata
    afresh, so that nothing a student wrote there survives.
    """

    def preprocess(self, nb, resources):
        nb.metadata["rl101"] = {}
        try:
            from nbgrader.coursedir import CourseDirectory

            cd = CourseDirectory(config=self.config)
            info = resources["nbgrader"]
            path = os.path.join(cd.format_path(cd.source_directory, ".", info["assignment"]),
                                f"{info['notebook']}.ipynb")
            src = nbformat.read(path, as_version=4)
        except Exception as exc:  # noqa: BLE001 - no source to compare with: say so
            nb.metadata["rl101"]["structure"] = [f"not checked: no source notebook ({exc})"]
            return nb, resources
        findings = recover_renamed_solutions(nb, src)
        findings += structure_findings(nb, src)
        if findings:
            nb.metadata["rl101"]["structure"] = findings
            self.log.warning("structure: %s", findings)
        return nb, resources


def recover_renamed_solutions(nb, src) -> list[str]:
    """Give back its ``grade_id`` to a solution cell whose id was changed, where that is
    unambiguous: a code cell with an id the release does not have, between two known cells,
    where the release has exactly one solution cell that the submission lacks. Without it the
    student's answer would not run (only the release's solution cells do); a renamed test or
    locked cell needs nothing, it is restored from the gradebook."""
    order = [_meta(c).get("grade_id") for c in src.cells if _meta(c).get("grade_id")]
    rank = {g: i for i, g in enumerate(order)}
    solution = {_meta(c)["grade_id"] for c in src.cells
                if _meta(c).get("grade_id") and _meta(c).get("solution") and c.cell_type == "code"}
    present = {_meta(c).get("grade_id") for c in nb.cells}
    out = []
    for i, cell in enumerate(nb.cells):
        gid = _meta(cell).get("grade_id")
        if not gid or gid in rank or cell.get("cell_type") != "code":
            continue
        before = [rank[g] for g in (_meta(c).get("grade_id") for c in nb.cells[:i]) if g in rank]
        after = [rank[g] for g in (_meta(c).get("grade_id") for c in nb.cells[i + 1:]) if g in rank]
        lo, hi = (max(before) if before else -1), (min(after) if after else len(order))
        missing = [g for g in order[lo + 1:hi] if g in solution and g not in present]
        if len(missing) == 1:
            cell.metadata["nbgrader"]["grade_id"] = missing[0]
            present.add(missing[0])
            out.append(f"cell {i + 1}: grade_id {gid!r} changed; graded as the release's "
                       f"solution cell {missing[0]!r}")
    return out


def structure_findings(nb, src) -> list[str]:
    """How the cells of ``nb`` (a submission) differ from the source notebook ``src``."""
    ref = {}
    order = []
    plain_code = {_norm(c.source) for c in src.cells
                  if c.cell_type == "code" and not _meta(c).get("grade_id")}
    for c in src.cells:
        gid = _meta(c).get("grade_id")
        if gid:
            ref[gid] = c
            order.append(gid)
    out: list[str] = []
    seen: list[str] = []
    added = 0
    for i, cell in enumerate(nb.cells):
        meta = _meta(cell)
        gid = meta.get("grade_id")
        if not gid:
            if cell.get("cell_type") == "code" and _norm(cell.get("source", "")) and \
                    _norm(cell.get("source", "")) not in plain_code:
                added += 1
            elif cell.get("cell_type") == "raw":
                added += 1
            continue
        if gid not in ref:
            out.append(f"cell {i + 1}: grade_id {gid!r} is not in the release (not run)")
            continue
        if gid in seen:
            out.append(f"cell {i + 1}: a second cell {gid!r} (not run)")
            continue
        seen.append(gid)
        want = _meta(ref[gid])
        for flag in ("solution", "locked", "grade"):
            if bool(meta.get(flag)) != bool(want.get(flag)):
                out.append(f"cell {gid!r}: metadata {flag} changed to {bool(meta.get(flag))}")
        if want.get("grade") and meta.get("points") != want.get("points"):
            out.append(f"cell {gid!r}: points changed to {meta.get('points')!r}")
        if cell.get("cell_type") != ref[gid].cell_type:
            out.append(f"cell {gid!r}: cell type changed to {cell.get('cell_type')!r}")
        if want.get("locked") and not want.get("solution") and \
                _norm(cell.get("source", "")) != _norm(strip_hidden(ref[gid].source)):
            out.append(f"cell {gid!r}: a locked cell was edited (the release's text is run)")
    if added:
        out.append(f"{added} cell(s) added to the release's (not run)")
    missing = [g for g in order if g not in seen and (_meta(ref[g]).get("locked")
                                                       or _meta(ref[g]).get("grade")
                                                       or _meta(ref[g]).get("solution"))]
    if missing:
        out.append(f"cells deleted: {', '.join(missing)}")
    kept = [g for g in order if g in seen]
    if kept != seen:
        out.append("cells reordered (they run in the release's order of the submission's "
                   "cells; tests see what the cells above them defined)")
    return out


# -------------------------------------------------------------------------------------------
# what a browser may render of a submission
# -------------------------------------------------------------------------------------------
#: output mime types shown in the feedback and the formgrader: text and raster images only
SAFE_MIME = ("text/plain", "image/png", "image/jpeg", "image/gif")
_IMAGE_B64 = __import__("re").compile(r"^[A-Za-z0-9+/=\s]*$")


def _escape_markdown(text: str) -> str:
    import re

    text = text.replace("&", "&amp;").replace("<", "&lt;").replace(">", "&gt;")
    # links and images to javascript:/data:/vbscript: URLs become inert
    return re.sub(r"\]\(\s*(?:javascript|data|vbscript)\s*:", "](#removed:", text, flags=re.I)


class SanitizeOutputs(NbGraderPreprocessor):
    """Leave nothing in a graded notebook that a browser could execute.

    nbconvert's HTML exporter (the feedback page) and the formgrader render ``text/html``,
    ``image/svg+xml``, ``text/markdown``, ``application/javascript`` outputs, raw cells and the
    HTML inside markdown cells as they are: a solution cell that displays
    ``<script>...</script>`` or ``<img onerror=...>`` would run it in the student's and the
    instructor's browser. This preprocessor keeps of every output only :data:`SAFE_MIME`
    (text, which the templates escape, and raster images, checked to be base64), turns raw
    cells into escaped text, and escapes the HTML of every markdown cell that is not a locked
    cell of the release (the student's answers, added cells). Run it after execution
    (autograde) and again on the feedback.
    """

    def preprocess(self, nb, resources):
        removed = 0
        for cell in nb.cells:
            meta = _meta(cell)
            if cell.get("cell_type") == "raw":
                cell.cell_type = "markdown"
                cell.pop("outputs", None)
                cell.pop("execution_count", None)
                cell.metadata.pop("format", None)
                cell.metadata.pop("raw_mimetype", None)
                cell.source = _escape_markdown(cell.get("source", ""))
                removed += 1
                continue
            if cell.get("cell_type") == "markdown":
                cell.pop("attachments", None)
                if not meta.get("locked") or meta.get("solution"):
                    cell.source = _escape_markdown(cell.get("source", ""))
                continue
            outputs = []
            for out in cell.get("outputs", []):
                if out.get("output_type") in ("display_data", "execute_result"):
                    data = {k: v for k, v in out.get("data", {}).items() if k in SAFE_MIME}
                    for k in [k for k in data if k.startswith("image/")]:
                        if not isinstance(data[k], str) or not _IMAGE_B64.match(data[k]):
                            data.pop(k)
                    if len(data) != len(out.get("data", {})):
                        removed += 1
                    if not data:
                        continue
                    out["data"] = data
                    out["metadata"] = {}
                outputs.append(out)
            if "outputs" in cell:
                cell.outputs = outputs
        if removed:
            _rl101_meta(nb)["unsafe_outputs_removed"] = removed
        return nb, resources


class _KernelTransport:
    """The data link of :mod:`rl101.instructor.trusted` to the kernel of a
    :class:`TwoProcessExecute`: per test cell, one silent ``execute_request`` starts
    :func:`rl101._remote.serve_socket` in the kernel's main thread, and the requests travel
    over a Unix socket (relayed into the sandbox by its launcher): a round trip costs well
    under a millisecond, where an ``execute_request`` costs about ten."""

    CONNECT_TIMEOUT = 60.0
    GRACE = 15.0  # after an interrupt, how long the reply may take before the kernel is lost

    def __init__(self, ex: TwoProcessExecute):
        self.ex = ex
        self.sock = None
        self.msg_id = None

    def _path(self) -> tuple[str, str]:
        from rl101.instructor.sandbox import KERNEL_DIR, RPC_SOCKET, rpc_socket_path

        return rpc_socket_path(self.ex.km.connection_file), f"{KERNEL_DIR}/{RPC_SOCKET}"

    def _open(self) -> None:
        import socket
        import time

        from rl101.instructor.trusted import BadReply, KernelDied

        host, inner = self._path()
        expr = ('__import__("rl101._remote", fromlist=["serve_socket"])'
                f".serve_socket({[inner, host]!r})")
        self.msg_id = self.ex.kc.execute("", silent=True, store_history=False,
                                         allow_stdin=False, user_expressions={"r": expr},
                                         stop_on_error=False)
        deadline = time.monotonic() + self.CONNECT_TIMEOUT
        while True:
            sock = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
            try:
                sock.connect(host)
                break
            except (FileNotFoundError, ConnectionRefusedError):
                sock.close()
            reply = self._reply(0.05)
            if reply is not None:  # the kernel answered before listening: it cannot serve
                self.msg_id = None
                value = (reply.get("content", {}).get("user_expressions") or {}).get("r", {})
                raise BadReply("the kernel did not open the grader's link "
                               f"({value.get('ename')}: {str(value.get('evalue'))[:200]})")
            if time.monotonic() > deadline:
                if not self._alive():
                    raise KernelDied("the kernel died")
                raise BadReply("the kernel did not open the grader's link in time")
        self.sock = sock

    def _alive(self) -> bool:
        from jupyter_core.utils import ensure_async
        from nbclient.util import run_sync

        async def alive():
            return await ensure_async(self.ex.km.is_alive())

        return run_sync(alive)()

    def _reply(self, timeout: float):
        """The kernel's reply to the serving request, if it comes within ``timeout``."""
        import queue

        from jupyter_core.utils import ensure_async
        from nbclient.util import run_sync

        async def get():
            import time

            end = time.monotonic() + timeout
            while True:
                try:
                    msg = await ensure_async(self.ex.kc.shell_channel.get_msg(
                        timeout=max(0.0, end - time.monotonic())))
                except queue.Empty:
                    return None
                if msg.get("parent_header", {}).get("msg_id") == self.msg_id:
                    return msg

        return run_sync(get)()

    def _recv(self, n: int) -> bytes | None:
        from rl101._remote import _recv_exactly  # the kernel's end reads frames the same way

        return _recv_exactly(self.sock, n)

    def exchange(self, raw: bytes, timeout: float | None) -> dict:
        import socket
        import struct

        from rl101.instructor.trusted import MAX_REPLY_CHARS, BadReply, KernelDied, KernelTimeout

        if self.sock is None:
            self._open()
        self.sock.settimeout(timeout)
        interrupted = False
        try:
            self.sock.sendall(struct.pack(">I", len(raw)) + raw)
            while True:
                try:
                    head = self._recv(4)
                    break
                except (TimeoutError, socket.timeout):
                    if interrupted:
                        self._lose()
                        raise UnresponsiveKernelError() from None
                    from jupyter_core.utils import ensure_async
                    from nbclient.util import run_sync

                    async def interrupt():
                        await ensure_async(self.ex.km.interrupt_kernel())

                    run_sync(interrupt)()
                    interrupted = True
                    self.sock.settimeout(self.GRACE)
            if head is None:
                self._lose()
                if not self._alive():
                    raise KernelDied("the kernel died while it ran the student's code")
                raise BadReply("the kernel closed the grader's link")
            (n,) = struct.unpack(">I", head)
            if n > MAX_REPLY_CHARS:
                self._lose()
                raise BadReply(f"a reply of {n} bytes is more than the grader accepts")
            self.sock.settimeout(max(timeout or 0, 60))
            body = self._recv(n)
        except (BrokenPipeError, ConnectionResetError):
            self._lose()
            if not self._alive():
                raise KernelDied("the kernel died while it ran the student's code") from None
            raise BadReply("the kernel closed the grader's link") from None
        if body is None:
            self._lose()
            raise BadReply("the kernel's reply was cut short")
        if interrupted:
            raise KernelTimeout("the student's code did not finish within the time limit")
        try:
            payload = json.loads(body)
        except ValueError:
            raise BadReply("the kernel's reply is not JSON") from None
        return payload

    def _lose(self) -> None:
        if self.sock is not None:
            self.sock.close()
        self.sock = None

    def close(self) -> None:
        """End the cell's requests: the kernel's serving request returns."""
        import struct

        if self.sock is None:
            return
        try:
            self.sock.sendall(struct.pack(">I", 3) + b"end")
        except OSError:
            pass
        self._lose()
        if self.msg_id is not None:
            self._reply(30.0)
            self.msg_id = None
        from nbclient.util import run_sync

        run_sync(self.ex._drain_iopub)()


#: added to the feedback page's stylesheet: long lines wrap, wide tables and code scroll in
#: their own box (not the page), the page fits a phone's width
FEEDBACK_CSS = """
body { overflow-wrap: anywhere; }
div#notebook-container { max-width: 60em; margin: 0 auto; padding: 0 0.5em;
  box-sizing: border-box; }
div.output_area pre, div.output_subarea pre, div.output_text pre {
  white-space: pre-wrap; word-break: break-word; overflow-wrap: anywhere; }
div.input_area pre { overflow-x: auto; }
div.output_subarea { max-width: 100%; overflow-x: auto; }
img { max-width: 100%; height: auto; }
table { display: block; max-width: 100%; overflow-x: auto; }
div.prompt { min-width: 0 !important; }
@media (max-width: 600px) {
  div.prompt { display: none; }
  div.inner_cell, div.output_area { width: 100%; }
  div.cell, div.input, div.output_area { display: block; }
}
"""


class ReadableFeedback(NbGraderPreprocessor):
    """Make the feedback page readable on any screen and say which exercise each test is for.

    Each test cell's source starts with the heading of the exercise it tests (the nearest
    ``## ...`` markdown heading above it), and the page gets a viewport for phones and the
    wrapping rules of :data:`FEEDBACK_CSS` (through the stylesheet the template inlines).
    """

    def preprocess(self, nb, resources):
        heading = None
        for cell in nb.cells:
            if cell.get("cell_type") == "markdown":
                first = cell.get("source", "").lstrip().splitlines()[:1]
                if first and first[0].startswith("## "):
                    heading = first[0][3:].strip()
                continue
            meta = _meta(cell)
            if cell.get("cell_type") == "code" and meta.get("grade") and not meta.get(
                    "solution") and heading:
                cell.source = f"# Tests of: {heading}\n{cell.get('source', '')}"
        inlining = resources.setdefault("inlining", {})
        css = inlining.setdefault("css", [])
        # the template writes each entry inside <style>...</style> in <head>: the viewport
        # element goes between two of them
        css.append(FEEDBACK_CSS + '</style>\n<meta name="viewport" content="width=device-width, '
                   'initial-scale=1">\n<style type="text/css">')
        return nb, resources
