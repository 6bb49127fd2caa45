"""`rl101 bundle DIR`: the public student repository holds the release notebooks at the
website's paths and the package they import, nothing from course/source and nothing of the
instructor's; it installs, by its own instructions only, into a fresh venv where a release
notebook's Colab cell, setup cell and visible tests run (students' three ways in: Colab,
Binder, a laptop). And the ``rl101`` command works by its full path, without an active venv."""

from __future__ import annotations

import importlib.metadata
import os
import shutil
import subprocess
import sys
import tomllib
from pathlib import Path

import nbformat
import pytest
from conftest import ROOT, assignments, make_workspace, solved_notebook

from rl101.instructor.pipeline import (
    INSTRUCTOR_DEPENDENCIES,
    MARKERS,
    TORCH_REQUIREMENT,
    colab_problems,
    colab_source,
    student_repository,
    third_party_imports,
    write_bundle,
)

pytestmark = pytest.mark.xdist_group("bundle")

URL = student_repository(ROOT)


@pytest.fixture(scope="module")
def bundle(tmp_path_factory):
    """(instructor workspace, student bundle) written once for this module."""
    tmp = tmp_path_factory.mktemp("bundle")
    root = make_workspace(tmp / "instructor", book=False)
    return root, write_bundle(tmp / "student", root=root)


def _requirement_names(specs) -> set[str]:
    import re

    return {re.match(r"[A-Za-z0-9._-]+", s).group(0).lower().replace("_", "-") for s in specs}


def test_bundle_is_public_and_complete(bundle):
    root, dest = bundle
    assert not (dest / "course").exists()
    for a in assignments():
        nb_path = dest / "book" / "exercises" / f"{a}.ipynb"
        nb = nbformat.read(nb_path, 4)
        assert any("YOUR CODE HERE" in c.source for c in nb.cells)
        # the launch button's notebook installs the package of this very release
        assert colab_problems(nb_path, URL, (dest / "RELEASE").read_text().strip()) == []
    for path in dest.rglob("*"):
        if path.is_file() and path.suffix in {".ipynb", ".py", ".toml", ".md", ".txt"}:
            text = path.read_text()
            assert not any(m in text for m in MARKERS), path
    assert (dest / "rl101" / "grading.py").exists() and (dest / "rl101" / "dp.py").exists()
    assert (dest / "rl101" / "envs" / "gridworld.py").exists()
    assert not (dest / "rl101" / "instructor").exists() and not (dest / "rl101" / "bench").exists()
    names = {p.name for p in (dest / "rl101").rglob("*.py")}
    for private in ("grader.py", "pipeline.py", "nbgrader_ext.py", "sandbox.py", "integrity.py",
                    "sphinx_math.py", "bench_control.py", "chapters.py", "cli.py", "vi.py"):
        assert private not in names
    with pytest.raises(SystemExit, match="not empty"):
        write_bundle(dest, root=root)


def test_bundle_pyproject_is_the_students(bundle):
    """Laptop: no exact torch, no instructor dependency or command, every import covered."""
    _, dest = bundle
    project = tomllib.loads((dest / "pyproject.toml").read_text())["project"]
    deps = project["dependencies"]
    assert "scripts" not in project and "optional-dependencies" not in project
    assert TORCH_REQUIREMENT in deps and not any(d.startswith("torch=") for d in deps)
    names = _requirement_names(deps)
    assert names.isdisjoint(INSTRUCTOR_DEPENDENCIES)
    providers = importlib.metadata.packages_distributions()
    imported = third_party_imports(sorted((dest / "rl101").rglob("*.py")))
    assert "numpy" in imported and "nbgrader" not in imported
    for mod in imported:  # what the shipped code imports, the bundle installs
        assert _requirement_names(providers[mod]) & names, mod
    # rl101.testing ships (hidden tests and students' own property tests use it): hypothesis too
    assert "hypothesis" in names and (dest / "rl101" / "testing.py").exists()


def test_bundle_binder_installs_cpu_torch_and_the_package(bundle):
    _, dest = bundle
    req = (dest / "binder" / "requirements.txt").read_text().splitlines()
    assert "--extra-index-url https://download.pytorch.org/whl/cpu" in req
    assert TORCH_REQUIREMENT in req
    post = dest / "binder" / "postBuild"
    assert os.access(post, os.X_OK) and "pip install --no-cache-dir ." in post.read_text()
    laptop = (dest / "requirements.txt").read_text().splitlines()
    assert "." in laptop and not any(ln.startswith("torch") for ln in laptop)
    readme = (dest / "README.md").read_text()
    assert "download.pytorch.org/whl/cpu" in readme and f"git+{URL}" in readme


def _run_colab_cell(monkeypatch, *, on_colab: bool) -> list:
    import types

    calls = []
    monkeypatch.setattr(subprocess, "run", lambda cmd, **kw: calls.append((cmd, kw)))
    monkeypatch.delenv("COLAB_RELEASE_TAG", raising=False)
    if on_colab:
        monkeypatch.setitem(sys.modules, "google.colab", types.ModuleType("google.colab"))
    else:
        monkeypatch.delitem(sys.modules, "google.colab", raising=False)
    exec(colab_source(URL), {})  # noqa: S102 - the cell as students run it
    return calls


def test_colab_cell_pins_the_release(monkeypatch):
    assert f'"rl101 @ git+{URL}@v1.2-abc"' in colab_source(URL, "v1.2-abc")
    assert "@" not in colab_source(URL).split("git+")[1].split('"')[0]


def test_colab_cell_installs_on_colab_only(monkeypatch):
    assert _run_colab_cell(monkeypatch, on_colab=False) == []
    calls = _run_colab_cell(monkeypatch, on_colab=True)
    assert calls == [([sys.executable, "-m", "pip", "install", "-q", f"rl101 @ git+{URL}"],
                      {"check": True})]
    assert URL == "https://github.com/rl101-course/rl101-student"  # _config.yml repository.url


RUN_NOTEBOOK = """
import sys
import nbformat
from nbclient import NotebookClient

nb = nbformat.read(sys.argv[1], as_version=4)
nb.cells.append(nbformat.v4.new_code_cell(
    "import importlib.util, rl101\\n"
    "print('RL101', rl101.__file__)\\n"
    "print('INSTRUCTOR', importlib.util.find_spec('rl101.instructor'))"))
NotebookClient(nb, timeout=300, kernel_name="python3",
               resources={"metadata": {"path": sys.argv[2]}}).execute()
print(nb.cells[-1].outputs[0]["text"])
"""


@pytest.mark.slow
def test_bundle_installs_in_a_fresh_venv_and_runs_a_notebook(bundle, tmp_path):
    """A fresh venv, only the bundle's README instructions (torch's CPU build, then
    requirements.txt), then chapter 3's release notebook (PuLP's CBC solver, dp, plots) with
    the solutions filled in: its Colab cell, setup cell and visible tests pass."""
    uv = shutil.which("uv")
    if uv is None:
        pytest.skip("uv is not installed")
    root, dest = bundle
    venv = tmp_path / "venv"
    links = ["--find-links", "/opt/wheels"] if Path("/opt/wheels").is_dir() else []
    # the machine's environment (certificates, proxies, uv's cache), but no trace of the
    # instructor's venv: PATH holds the fresh venv and the system only
    env = {k: v for k, v in os.environ.items()
           if k not in {"VIRTUAL_ENV", "PYTHONPATH", "PYTHONHOME"} and not k.startswith("JUPYTER")}
    env.update(PATH=f"{venv / 'bin'}:/usr/bin:/bin", MPLBACKEND="Agg",
               JUPYTER_RUNTIME_DIR=str(tmp_path / "jupyter-runtime"))
    subprocess.run([uv, "venv", "-q", "--python", sys.executable, str(venv)], check=True,
                   env=env)
    py = str(venv / "bin" / "python")
    # README step 1: torch's CPU build (here: the one this machine's instructor env uses)
    torch = f"torch=={importlib.metadata.version('torch')}"
    subprocess.run([uv, "pip", "install", "-q", "--python", py, *links, torch], check=True,
                   env=env, cwd=dest)
    # README step 2: pip install -r requirements.txt (the package, JupyterLab)
    subprocess.run([uv, "pip", "install", "-q", "--python", py, *links, "-r",
                    "requirements.txt"], check=True, env=env, cwd=dest)
    nb = solved_notebook(root, "03-policy-iteration")
    nb_path = tmp_path / "solved.ipynb"
    nbformat.write(nb, nb_path)
    (tmp_path / "run.py").write_text(RUN_NOTEBOOK)
    # run where students' notebooks live (book/exercises/): rl101 must come from the venv
    proc = subprocess.run([py, str(tmp_path / "run.py"), str(nb_path),
                           str(dest / "book" / "exercises")], env=env,
                          capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]
    assert f"RL101 {venv}" in proc.stdout  # the bundle's package, installed in the fresh venv
    assert "INSTRUCTOR None" in proc.stdout


@pytest.mark.slow
def test_console_script_works_without_an_activated_venv(tmp_path):
    """``.venv/bin/rl101 grade`` with a PATH that lacks the venv: nbgrader creates the
    gradebook (running ``alembic``, found on PATH) and generates the release."""
    script = Path(sys.executable).parent / "rl101"
    if not script.exists():
        pytest.skip("no rl101 console script next to this interpreter")
    root = make_workspace(tmp_path / "course-copy", book=False)
    env = {k: v for k, v in os.environ.items() if k not in {"VIRTUAL_ENV", "PYTHONPATH"}}
    env["PATH"] = "/usr/bin:/bin"
    # nbgrader runs `alembic` from PATH: without the fix this fails ("No such file or directory")
    proc = subprocess.run([str(script), "grade", "01-mdps", "--no-feedback"], cwd=root, env=env,
                          capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, proc.stdout[-2000:] + proc.stderr[-2000:]
    assert (root / "course" / "gradebook.db").exists()
    assert (root / "course" / "release" / "01-mdps" / "01-mdps.ipynb").exists()
    assert "0 submissions graded" in proc.stdout


def test_unchanged_releases_are_not_regenerated(tmp_path, monkeypatch):
    """``rl101 book``'s fast path: a stamp skips ``generate_assignment`` for a chapter whose
    source, configuration, release notebook and gradebook entry are as they were; any change
    regenerates it (and only it)."""
    from rl101.instructor import pipeline

    root = make_workspace(tmp_path / "ws", book=False)
    a = "01-mdps"
    release = root / "course" / "release" / a / f"{a}.ipynb"
    pipeline.generate_release(root, [a])  # the real nbgrader: release + gradebook entry
    assert release.exists() and pipeline.stale_releases(root, [a]) == []
    assert set(pipeline.stale_releases(root)) == set(assignments()) - {a}

    calls = []
    real = pipeline.nbgrader
    monkeypatch.setattr(pipeline, "nbgrader", lambda r, *args, **kw: calls.append(args[1]))
    pipeline.generate_release(root, [a])
    assert calls == []  # nothing changed: nbgrader is not run
    src = root / "course" / "source" / a / f"{a}.ipynb"
    src.write_text(src.read_text().replace("Chapter 1 exercises", "Chapter 1 exercises!"))
    assert pipeline.stale_releases(root, [a]) == [a]
    monkeypatch.setattr(pipeline, "nbgrader", real)
    pipeline.generate_release(root, [a])  # a changed source regenerates, for real
    assert "Chapter 1 exercises!" in release.read_text()
    assert pipeline.stale_releases(root, [a]) == []
    for path in (release, root / "course" / "gradebook.db", root / "course" / "nbgrader_config.py"):
        saved = path.read_bytes()  # the release edited, the gradebook gone, the config changed
        path.unlink() if path.suffix == ".db" else path.write_bytes(saved + b"\n")
        assert pipeline.stale_releases(root, [a]) == [a], path.name
        path.write_bytes(saved)
        assert pipeline.stale_releases(root, [a]) == []
    monkeypatch.setattr(pipeline, "nbgrader", lambda r, *args, **kw: calls.append(args[1]))
    assert pipeline.generate_release(root, [a], force=True) == [release] and calls == [a]
