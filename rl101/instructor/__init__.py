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
