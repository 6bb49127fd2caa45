"""Sphinx extension: the student's path through the website (issue 19).

- **Downloads and launch buttons.** sphinx-book-theme's download button links the page's
  source under ``_sources/`` (not published: ``html_copy_source`` is off) and its launch
  buttons open ``book/NN-slug.md`` in the student repository, which holds no ``.md`` file.
  Here each page's buttons are rewritten to what a student can run: an exercise page offers
  its notebook (``book/exercises/NN-slug.ipynb``, written into the site as the bundle has it,
  Colab cell pinned to the release); a chapter page its explore notebook (the page's slider
  cells, ``book/explore/NN-slug.ipynb``) and its exercise notebook; the launch buttons open
  the same paths in the student repository; pages without a notebook (intro, instructor
  guide) have no launch button and only "print to PDF".
- **The course map**: the ``rl101-chapters`` directive writes the intro's chapter table from
  the chapter registry (:mod:`rl101.instructor.chapters`).
- **Figures**: a cell's figure gets alt text from what the cell draws (titles, axis labels)
  instead of its file path.
- **Icons**: the theme's Font Awesome script (1.5 MB on every page, every icon) is replaced
  in the built site by a script holding only the icons the site uses, drawn as inline SVG.
"""

from __future__ import annotations

import json
import re
from pathlib import Path

from docutils import nodes
from docutils.parsers.rst import Directive

from rl101.instructor.chapters import CHAPTERS

# -------------------------------------------------------------------------------------------
# downloads and launch buttons
# -------------------------------------------------------------------------------------------


def _targets(app) -> dict[str, list[tuple[str, str]]]:
    """pagename -> [(path of a notebook in the site and the student repository, label)];
    the first one is what the launch buttons open."""
    out: dict[str, list[tuple[str, str]]] = {}
    explore = getattr(app.env, "rl101_explore", set())
    for c in CHAPTERS:
        exercise = (f"book/exercises/{c.slug}.ipynb", "exercise notebook")
        out[f"book/exercises/{c.slug}"] = [exercise]
        page = [exercise]
        if c.slug in explore:
            page = [(f"book/explore/{c.slug}.ipynb", "explore notebook (sliders)"), exercise]
        out[c.toc_page] = page
    return out


def _init(app) -> None:
    from rl101.instructor import pipeline

    root = Path(app.srcdir)
    app.env.rl101_explore = set()
    try:
        app.env.rl101_explore = set(pipeline.explore_notebooks(root))
    except Exception as exc:  # noqa: BLE001 - named in the build's warnings
        from sphinx.util import logging

        logging.getLogger(__name__).warning(f"rl101: explore notebooks: {exc}")


def _buttons(app, pagename, templatename, context, doctree) -> None:
    buttons = context.get("header_buttons")
    if buttons is None:
        return
    pathto = context["pathto"]
    targets = _targets(app).get(pagename, [])
    kept = []
    for group in buttons:
        label = group.get("label", "")
        if label == "download-buttons":
            dl = [{"type": "link", "url": pathto(path, 1), "text": ".ipynb",
                   "icon": "fas fa-code", "tooltip": f"Download the {what}",
                   "label": f"download-{Path(path).parent.name}-button"}
                  for path, what in targets]
            dl += [b for b in group.get("buttons", []) if b.get("type") == "javascript"]
            group["buttons"] = dl
        elif label == "launch-buttons":
            if not targets:
                continue
            source = app.env.doc2path(pagename, base=False)
            target = targets[0][0]
            for b in group.get("buttons", []):
                if b.get("type") == "link":
                    url = b["url"]
                    for ext in (".md", ".ipynb"):
                        url = url.replace(f"{pagename}{ext}", target)
                    b["url"] = url.replace(str(source), target)
        kept.append(group)
    context["header_buttons"] = kept


def _write_downloads(app, exception) -> None:
    """The notebooks the buttons link, at the student repository's paths."""
    if exception is not None or app.builder.format != "html":
        return
    import nbformat

    from rl101.instructor import pipeline

    root = Path(app.srcdir)
    out = Path(app.outdir)
    url = pipeline.student_repository(root)
    releases = [root / "course" / "release" / c.slug / f"{c.slug}.ipynb" for c in CHAPTERS]
    tag = pipeline.release_tag(root, releases)
    (out / "book" / "exercises").mkdir(parents=True, exist_ok=True)
    for nb in releases:
        if nb.exists():
            (out / "book" / "exercises" / nb.name).write_bytes(
                pipeline.student_notebook(nb, url, tag))
    explore = pipeline.explore_notebooks(root, url, tag)
    if explore:
        (out / pipeline.EXPLORE_DIR).mkdir(parents=True, exist_ok=True)
        for slug, nb in explore.items():
            (out / pipeline.EXPLORE_DIR / f"{slug}.ipynb").write_text(nbformat.writes(nb) + "\n")


# -------------------------------------------------------------------------------------------
# the course map
# -------------------------------------------------------------------------------------------


class ChapterTable(Directive):
    """``rl101-chapters``: the chapter table of the registry (number, page, summary)."""

    has_content = False

    def run(self):
        rows = ["| | chapter | what you implement |", "|---|---|---|"]
        for c in CHAPTERS:
            rows.append(f"| {c.number} | {{doc}}`/{c.toc_page}` | {c.summary} |")
        container = nodes.container(classes=["rl101-chapters"])
        self.state.nested_parse(rows, self.content_offset, container)
        return [container]


# -------------------------------------------------------------------------------------------
# alt text of figures
# -------------------------------------------------------------------------------------------
_CALL_STRING = r"""\(\s*[rfb]{0,2}(["'])((?:\\.|(?!\1).)*)\1"""
_TITLE = re.compile(r"\b(?:set_title|suptitle|title)" + _CALL_STRING)
_XLABEL = re.compile(r"\b(?:set_xlabel|xlabel)" + _CALL_STRING)
_YLABEL = re.compile(r"\b(?:set_ylabel|ylabel)" + _CALL_STRING)


def _plain(text: str) -> str:
    text = text.replace("\\n", " ").replace("\\t", " ")
    text = re.sub(r"\{[^{}]*\}", "…", text) if "{" in text else text
    if len(re.sub(r"[…\W]", "", text)) < 0.6 * len(text) - 2 or text.count("…") > 2:
        return ""  # mostly computed ({...} of an f-string): it says nothing
    text = text.replace("$", "").replace("\\\\", "\\")
    text = re.sub(r"\\([A-Za-z]+)", r"\1", text)
    return re.sub(r"\s+", " ", text).strip(" ,;")


def figure_alt(code: str, section: str = "") -> str:
    """Alt text for the figure a code cell draws: its titles, then what its axes show."""
    titles = [_plain(m.group(2)) for m in _TITLE.finditer(code)]
    xs = [_plain(m.group(2)) for m in _XLABEL.finditer(code)]
    ys = [_plain(m.group(2)) for m in _YLABEL.finditer(code)]
    parts = []
    if titles:
        parts.append("; ".join(dict.fromkeys(t for t in titles if t)))
    if ys and xs:
        parts.append(f"{ys[0]} against {xs[0]}")
    text = ". ".join(p for p in parts if p)
    if not text:
        text = (f"the figure of the section \u201c{_plain(section)}\u201d" if section
                else "the cell's figure")
    return ("Figure: " + text)[:400]


def _alt_text(app, doctree, docname) -> None:
    for img in doctree.findall(nodes.image):
        alt = img.get("alt", "")
        if alt and not re.search(r"\.(png|svg|jpe?g|gif)$|_images/|^\.\.?/|^[0-9a-f]{20,}", alt):
            continue
        cell = img.parent
        while cell is not None and "cell" not in cell.get("classes", []):
            cell = cell.parent
        code = ""
        if cell is not None:
            code = "\n".join(b.astext() for b in cell.findall(nodes.literal_block))
        section = ""
        sec = img.parent
        while sec is not None and not isinstance(sec, nodes.section):
            sec = sec.parent
        if sec is not None and sec.children and isinstance(sec[0], nodes.title):
            section = sec[0].astext()
        img["alt"] = figure_alt(code, section)


# -------------------------------------------------------------------------------------------
# icons: only those the site uses, as inline SVG
# -------------------------------------------------------------------------------------------
_PACKS = {"fab": "fab", "fa-brands": "fab", "far": "far", "fa-regular": "far",
          "fas": "fas", "fa-solid": "fas", "fa": "fas"}
_ENTRY = re.compile(r'(?:"([\w-]+)"|([A-Za-z_]\w*)):\[(\d+),(\d+),\[[^\]]*\],"[0-9a-f]*",'
                    r'("(?:[^"\\]|\\.)*"|\[[^\]]*\])\]')


def fontawesome_icons(script: str) -> dict[str, dict[str, list]]:
    """pack (fab, far, fas) -> icon name -> [width, height, path data], from the theme's
    Font Awesome script (three ``var p={...}`` packs, each handed to ``d("fab", p)``...)."""
    packs: dict[str, dict[str, list]] = {}
    for m in re.finditer(r'var p=\{', script):
        end = script.find('(function(){d("', m.end())
        if end < 0:
            continue
        pack = script[end + len('(function(){d("'):end + len('(function(){d("') + 3]
        body = script[m.end():end]
        icons = packs.setdefault(pack, {})
        for e in _ENTRY.finditer(body):
            name = e.group(1) or e.group(2)
            path = json.loads(e.group(5))
            if isinstance(path, list):
                path = " ".join(path)
            icons[name] = [int(e.group(3)), int(e.group(4)), path]
    return packs


ICON_JS = r"""/* rl101: the site's icons as inline SVG, replacing Font Awesome's script (all icons,
 * 1.5 MB) with the few the site uses. Icons from Font Awesome Free (CC BY 4.0). */
(function () {
  var I = __ICONS__;
  var P = {"fab": "fab", "fa-brands": "fab", "far": "far", "fa-regular": "far",
           "fas": "fas", "fa-solid": "fas", "fa": "fas"};
  var NS = "http://www.w3.org/2000/svg";
  function draw(el) {
    var cls = (el.getAttribute("class") || "").split(/\s+/), pack = "fas", d = null;
    cls.forEach(function (c) { if (P[c]) { pack = P[c]; } });
    cls.forEach(function (c) {
      if (!d && c.indexOf("fa-") === 0) {
        var n = c.slice(3);
        d = (I[pack] && I[pack][n]) || (I.fas && I.fas[n]) || (I.fab && I.fab[n]) || null;
      }
    });
    if (!d) { return; }
    var svg = document.createElementNS(NS, "svg");
    svg.setAttribute("viewBox", "0 0 " + d[0] + " " + d[1]);
    svg.setAttribute("class", "svg-inline--fa " + cls.join(" "));
    svg.setAttribute("aria-hidden", "true");
    svg.setAttribute("focusable", "false");
    svg.setAttribute("role", "img");
    var path = document.createElementNS(NS, "path");
    path.setAttribute("fill", "currentColor");
    path.setAttribute("d", d[2]);
    svg.appendChild(path);
    el.replaceWith(svg);
  }
  function all(root) {
    (root.querySelectorAll ? root : document).querySelectorAll("i[class*='fa-'], span.fa, i.fa")
      .forEach(draw);
  }
  var css = document.createElement("style");
  css.textContent = ".svg-inline--fa{display:inline-block;height:1em;overflow:visible;" +
    "vertical-align:-.125em;box-sizing:content-box}.svg-inline--fa.fa-lg{height:1.25em;" +
    "vertical-align:-.2em}.svg-inline--fa.fa-fw{width:1.25em}";
  document.head.appendChild(css);
  function start() {
    all(document);
    new MutationObserver(function (ms) {
      ms.forEach(function (m) {
        m.addedNodes.forEach(function (n) {
          if (n.nodeType === 1) {
            if (n.matches && n.matches("i[class*='fa-']")) { draw(n); } else { all(n); }
          }
        });
      });
    }).observe(document.documentElement, {childList: true, subtree: true});
  }
  if (document.readyState === "loading") {
    document.addEventListener("DOMContentLoaded", start);
  } else { start(); }
})();
"""

_USED = re.compile(r"\bfa-([a-z0-9][a-z0-9-]*)")


def _icons(app, exception) -> None:
    if exception is not None or app.builder.format != "html":
        return
    out = Path(app.outdir)
    script = out / "_static" / "scripts" / "fontawesome.js"
    if not script.exists():
        return
    text = script.read_text(errors="ignore")
    if not text.startswith("/*!") and "var p={" not in text:
        return  # already replaced (an incremental build)
    packs = fontawesome_icons(text)
    used: set[str] = set()
    for path in out.rglob("*"):
        if path.suffix in {".html", ".js"} and path != script and "mathjax" not in path.parts:
            used |= set(_USED.findall(path.read_text(errors="ignore")))
    subset = {pack: {n: icons[n] for n in sorted(used) if n in icons}
              for pack, icons in packs.items()}
    subset = {k: v for k, v in subset.items() if v}
    script.write_text(ICON_JS.replace("__ICONS__", json.dumps(subset, separators=(",", ":"))))
    (out / "_static" / "scripts" / "fontawesome.js.map").unlink(missing_ok=True)


def setup(app):
    app.add_directive("rl101-chapters", ChapterTable)
    app.connect("builder-inited", _init)
    app.connect("html-page-context", _buttons, priority=900)
    app.connect("doctree-resolved", _alt_text)
    app.connect("build-finished", _write_downloads)
    app.connect("build-finished", _icons)
    return {"parallel_read_safe": True, "parallel_write_safe": True, "version": "1"}
