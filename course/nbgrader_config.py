"""nbgrader configuration for the rl101 course (instructor side).

Every nbgrader command run from this directory (or given ``--config`` with this file) uses it,
and so does ``rl101 grade``. Paths are computed from this file's location, so the course works
from any checkout. The gradebook is SQLite (``gradebook.db`` here): fine for one grader at a
time, not for several concurrent graders (use PostgreSQL via ``c.CourseDirectory.db_url`` then).
"""

import os
from pathlib import Path

from nbconvert.preprocessors import ClearMetadataPreprocessor, CSSHTMLHeaderPreprocessor
from nbgrader.preprocessors import (
    AssignLatePenalties,
    CheckCellMetadata,
    ClearOutput,
    DeduplicateIds,
    GetGrades,
    IgnorePattern,
    LimitOutput,
    OverwriteCells,
    OverwriteKernelspec,
    SaveAutoGrades,
)

from rl101.instructor import sandbox
from rl101.instructor.nbgrader_ext import (
    FailClosedScores,
    IntegrityScan,
    ReadableFeedback,
    RestoreCells,
    SanitizeOutputs,
    StripHidden,
    StructureCheck,
    TwoProcessExecute,
)

c = get_config()  # noqa: F821 - provided by traitlets when nbgrader loads this file

ROOT = Path(__file__).resolve().parent

c.CourseDirectory.root = str(ROOT)
c.CourseDirectory.course_id = "rl101"
c.CourseDirectory.db_url = os.environ.get("RL101_DB_URL", f"sqlite:///{ROOT / 'gradebook.db'}")
c.CourseDirectory.ignore = [".ipynb_checkpoints", "*.pyc", "__pycache__", ".DS_Store"]

# -- the sandbox: student code runs under bubblewrap (rl101/instructor/sandbox.py) ------------------------
# no network, course sources / gradebook / other students hidden, read-only file system,
# memory and CPU limits. A configured kernel name wins over the notebook's
# metadata.kernelspec, so editing the notebook cannot pick another kernel. Without bwrap the
# kernel refuses to start (RL101_UNSAFE_NO_SANDBOX=1 opts out, for development only).
c.Execute.kernel_name = sandbox.ensure_kernelspec(course_root=ROOT)

# -- execution: per-cell time limit, robust to dying kernels ---------------------------------
c.Execute.timeout = int(os.environ.get("RL101_CELL_TIMEOUT", "60"))
c.Execute.interrupt_on_timeout = True
c.ResilientExecute.max_kernel_deaths = 5

# -- autograde: restore deleted cells, survive dead kernels, scan for cheats -------------------
c.Autograde.sanitize_preprocessors = [
    StructureCheck,  # first: the submission as handed in, against the release
    RestoreCells,
    ClearOutput,
    DeduplicateIds,
    OverwriteKernelspec,
    OverwriteCells,
    CheckCellMetadata,
]
c.Autograde.autograde_preprocessors = [
    TwoProcessExecute,  # solution cells in the sandboxed kernel, test cells in this process
    IgnorePattern,
    ClearMetadataPreprocessor,
    LimitOutput,
    SanitizeOutputs,  # no script reaches the formgrader or the feedback
    IntegrityScan,
    FailClosedScores,  # nothing a student controls may be read as a score
    SaveAutoGrades,
    AssignLatePenalties,
    CheckCellMetadata,
]
c.ClearMetadataPreprocessor.preserve_nb_metadata_mask = {("language_info", "name"), ("rl101",)}

# -- feedback: never hand hidden tests to students ---------------------------------------------
c.GenerateFeedback.preprocessors = [GetGrades, CSSHTMLHeaderPreprocessor, StripHidden,
                                    SanitizeOutputs, ReadableFeedback]

# -- the student version ------------------------------------------------------------------------
c.ClearSolutions.code_stub = {"python": "# YOUR CODE HERE\nraise NotImplementedError()"}
c.ClearSolutions.text_stub = "YOUR ANSWER HERE"
