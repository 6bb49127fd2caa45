"""Instructor tooling for the rl101 course: never shipped to students, never imported by the library.

Modules: ``cli`` (the ``rl101`` command), ``pipeline`` (release notebooks, the website, the
student bundle), ``grader`` (``rl101 grade``: batch auto-grading, feedback, grades),
``nbgrader_ext`` (nbgrader preprocessors: the two-process execution, structure check, restore
cells, integrity scan, sanitised outputs, hidden-test stripping), ``trusted`` (the test cells'
side of the data-only link to the student's kernel), ``kernel_view`` (the kernel's copy of
``rl101``, without the reference implementations), ``integrity`` (AST scan of solution cells),
``similarity`` (``rl101 similarity``: solution cells against rl101's source and between
students, winnowed fingerprints), ``sandbox`` (the bubblewrap kernel that runs student code),
``sphinx_math`` (MathJax served from the build),
``chapters`` (the chapter registry that the pipeline, the toc check and the tests read).
"""

import sys as _sys

# jsonschema (imported by nbformat, hence by nbgrader and every tool here) imports the optional
# rfc3987_syntax for its "iri" / "iri-reference" format checks, and that module compiles a
# Lark grammar at import: about 1.7 s of CPU per process, paid by every `rl101` command and
# every nbgrader process. No schema these tools validate uses those formats, so the instructor
# processes go without them (only when jsonschema is not loaded yet: nothing loaded changes).
if "jsonschema" not in _sys.modules:
    _sys.modules.setdefault("rfc3987_syntax", None)


def fast_gradebook_creation() -> None:
    """Make nbgrader create gradebooks without running the ``alembic`` command.

    A new gradebook gets the migration head nbgrader's own migration scripts end at, which
    nbgrader learns by running ``alembic heads`` in a subprocess (:func:`nbgrader.api.
    get_alembic_version`): measured at 6.6 s of CPU (26 s of wall on a loaded 2-core machine)
    per new gradebook, and every ``rl101 grade`` makes at least three (the course's, one per
    grading slot). The same head, read in-process from the same scripts with alembic's own
    ``ScriptDirectory``, costs 0.2 s, once per process. Anything unexpected (no single head, an
    alembic error) falls back to nbgrader's own function: this changes speed, never a result.
    """
    import functools

    import nbgrader.api as api

    if getattr(api.get_alembic_version, "_rl101_fast", False):
        return
    original = api.get_alembic_version

    @functools.cache
    def get_alembic_version() -> str:
        try:
            from alembic.config import Config
            from alembic.script import ScriptDirectory
            from nbgrader.dbutil import ALEMBIC_DIR

            cfg = Config()
            cfg.set_main_option("script_location", ALEMBIC_DIR)
            heads = ScriptDirectory.from_config(cfg).get_heads()
        except Exception:  # noqa: BLE001 - nbgrader's way then
            heads = []
        return heads[0] if len(heads) == 1 else original()

    get_alembic_version._rl101_fast = True
    api.get_alembic_version = get_alembic_version
