"""The deep chapters' pages (7-11) use the intro's notation table: one symbol per meaning.

Greps the math of ``book/07..11-*.md`` for symbols the table retires. A quotation may still
use a deck's or a paper's symbol, with a translation: such lines carry the words "our" or
"Gymnasium" or "S&B" next to it, and are allowed.
"""

from __future__ import annotations

import re

import pytest
from conftest import ROOT

PAGES = sorted((ROOT / "book").glob("[01][0-9]-*.md"))
DEEP = [p for p in PAGES if 7 <= int(p.name[:2]) <= 11]

# (pattern in the page's math, what to write instead)
RETIRED = [
    (r"\\mathbf\{x\}\(", r"features are \boldsymbol\phi(x); x is the state"),
    (r"\bS_t\b|S_\{t\+1\}", "the state is x_t"),
    (r"R_\{t\+1\}", "the reward of step t is r_t"),
    (r"G_\{t:t\+n\}", r"the n-step return is \zeta_t^{(n)}"),
    (r"\\bar ?w|\\bar\\theta", r"target networks are \theta^-, w^-"),
    (r"\\tau\\?,? ?\\theta \+ \(1 - \\tau\)|\\tau w \+ \(1-\\tau\)", r"the Polyak rate is \xi"),
    (r"\\alpha\\log\\pi", r"SAC's temperature is \beta"),
    (r"\\mathrm\{Dir\}\(\\alpha\)", r"the Dirichlet concentration is \nu"),
    (r"p_i\^\\alpha", r"the priority exponent is \omega"),
    (r"\\dot\\theta", r"the pendulum's angle is \psi"),
]

MATH = re.compile(r"\$\$[\s\S]*?\$\$|\$[^$\n]+?\$")
ALLOWED = ("our ", "Gymnasium", "S&B", "Sutton & Barto write")


def _math_lines(text: str):
    for m in MATH.finditer(text):
        line = text[text.rfind("\n", 0, m.start()) + 1:text.find("\n", m.end())]
        yield m.group(0), line


def test_there_are_deep_pages():
    assert [p.name[:2] for p in DEEP] == ["07", "08", "09", "10", "11"]


@pytest.mark.parametrize("page", DEEP, ids=lambda p: p.name)
def test_no_retired_symbol(page):
    text = page.read_text(encoding="utf-8")
    found = []
    for math, line in _math_lines(text):
        if any(word in line for word in ALLOWED):
            continue
        for pattern, instead in RETIRED:
            if re.search(pattern, math):
                found.append(f"{math.strip()[:60]!r}: {instead}")
    assert not found, f"{page.name} uses retired symbols:\n" + "\n".join(found)


def test_intro_table_names_the_deep_symbols():
    intro = (ROOT / "book" / "intro.md").read_text(encoding="utf-8")
    for symbol in (r"\boldsymbol\phi(x)", r"\theta^-", r"\xi", r"\omega", r"\nu", r"\psi",
                   r"\zeta_t^{(n)}", r"\zeta_t^\lambda"):
        assert symbol in intro, f"the intro's notation table does not define {symbol}"
