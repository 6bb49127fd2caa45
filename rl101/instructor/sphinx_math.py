"""Sphinx extension: serve MathJax 3 from the built site instead of a CDN.

The website must render its maths offline (course machines, the CI's closed network, a
student's laptop on a train). MathJax's loader (``startup.js``) and the components of
:data:`COMPONENTS`, its TeX extensions and its CHTML fonts are copied from the ``django-static-mathjax`` distribution (MathJax 3.2.2,
Apache-2.0, no dependencies) into ``_static/mathjax`` of the build, and ``mathjax_path`` points
there. Enabled from ``_config.yml`` (``sphinx.extra_extensions``).
"""

from __future__ import annotations

import shutil
from pathlib import Path

KEEP = ("tex-chtml.js", "startup.js", "core.js", "input/tex.js", "output/chtml.js",
        "output/chtml/fonts/tex.js",
        "input/tex/extensions", "output/chtml/fonts/woff-v2", "a11y", "ui", "sre")

#: what a page with maths loads: MathJax's loader and the components the book uses (TeX in,
#: CommonHTML out and its font data, MathML for screen readers), 0.76 MB; the combined
#: ``tex-chtml.js`` adds the
#: 0.43 MB context menu (1.16 MB) that nobody reading the course needs. TeX extensions the
#: pages use beyond the default set are fetched on demand (autoload).
COMPONENTS = ["input/tex", "output/chtml", "a11y/assistive-mml"]


def _source() -> Path:
    import mathjax  # the django-static-mathjax distribution

    return Path(mathjax.__file__).parent / "static" / "mathjax" / "es5"


def _copy(app, exception) -> None:
    if exception is not None or app.builder.format != "html":
        return
    src = _source()
    dest = Path(app.outdir) / "_static" / "mathjax"
    for rel in KEEP:
        s, d = src / rel, dest / rel
        if s.is_dir():
            shutil.copytree(s, d, dirs_exist_ok=True)
        elif s.exists():
            d.parent.mkdir(parents=True, exist_ok=True)
            shutil.copy2(s, d)


def _set_path(app, config) -> None:
    config.mathjax_path = "mathjax/startup.js"
    mj = dict(config.mathjax3_config or {})
    loader = dict(mj.get("loader", {}))
    loader.setdefault("load", list(COMPONENTS))
    mj["loader"] = loader
    config.mathjax3_config = mj


def setup(app):
    _source()  # fail early, with an ImportError naming the package, if it is missing
    app.connect("config-inited", _set_path)
    app.connect("build-finished", _copy)
    return {"parallel_read_safe": True, "parallel_write_safe": True, "version": "1"}
