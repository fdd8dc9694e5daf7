"""Every figure, section and equation citation of the paper in the package, its docs and scripts
exists in the paper's LaTeX source (``../shared/paper/``, next to the repository), and the ones whose
subject the test can tell cite the right number.

Numbering rules (LaTeX's, for this source's ``article`` class):

* N1 Figures: one counter shared by ``figure``, ``figure*`` and ``wrapfigure`` environments, numbered
  1, 2, ... in the order they begin in the source (the incubator photo is Fig. 1).
* N2 Sections: ``\\section`` n, ``\\subsection`` n.m, ``\\subsubsection`` n.m.k, in source order;
  starred forms are unnumbered. A citation "Sec. n" of a top-level section is valid too.
* N3 Equations: only ``equation``/``align``/``eqnarray`` without a star are numbered; this source's
  are all ``equation*``, so it has no equation numbers and every "Eq. N" of the paper is invalid.

Citation rules (what the test reads as a citation of the paper):

* C1 The forms, case-sensitive: ``Fig.``/``Figs.``/``Figure``/``Figures``, ``Sec.``/``Secs.``/
  ``Section``/``Sections``/``§``, ``Eq.``/``Eqs.``/``Equation`` followed by a number, a list
  ("11, 12 and 13"), or a range ("4.1–4.2"; both ends checked). Lower-case "equations (1)-(2)" are
  twinbench's own numbered equations of :mod:`twinbench.system.plants`, not the paper's.
* C2 A citation is another work's, not the paper's, if its parenthetical group (or, outside
  parentheses, its line) names one of :data:`OTHER_WORKS`; every other citation is the paper's.
* C3 Subjects the test can tell (:data:`SUBJECTS`): a figure citation whose preceding text, in the
  same sentence (or table cell), names a figure's subject (violins of switch errors, of σ's, the failure run, the
  flow pipe, the error-measurement architecture) must cite that figure's number; likewise a section
  citation after a number the paper states in one place (0.204 in Sec. 4.1, 0.893 in Sec. 2.1), or
  after "bang-bang" (Sec. 2.2 defines it; Sec. 3.2 is "Digital Twin Uncertainty").
"""

from __future__ import annotations

import re
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PAPER = ROOT.parent / "shared" / "paper" / "000_07c67e3ca2affb47.txt"
SCANNED = ("src", "baselines", "docs", "examples", "benchmarks", "README.md", "CONTRIBUTING.md")
SUFFIXES = {".py", ".md", ".toml", ".txt", ".rst", ".cfg", ".yml", ".yaml"}

OTHER_WORKS = ("Montgomery", "Bar-Shalom")
"""Authors of other works cited by section in the scanned files (rule C2)."""

SUBJECTS: tuple[tuple[str, str, str], ...] = (
    ("fig", r"[Vv]iolin[^.]*error|error[^.]*violin", "11"),
    ("fig", r"[Vv]iolin[^.]*(σ|sigma|uncertaint)", "12"),
    ("fig", r"alarm marked|failure run|safe mode", "13"),
    ("fig", r"flow pipe", "5"),
    ("fig", r"error-measurement architecture", "10"),
    ("sec", r"0\.204", "4.1"),
    ("sec", r"0\.893", "2.1"),
    ("sec", r"bang-bang", "2.2"),
)
"""(kind, regex on the sentence before the citation, the number it must include) — rule C3."""

NUMBER = r"\d+(?:\.\d+)*"
ITEM = rf"(?:\({NUMBER}\)|{NUMBER})"
CITE = re.compile(
    r"(?P<kind>Figures|Figure|Figs\.|Fig\.|Sections|Section|Secs\.|Sec\.|§|Equation|Eqs\.|Eq\.)"
    rf"\s*~?\s*(?P<nums>{ITEM}(?:\s*(?:,|and|–|-|—|to)\s*{ITEM})*)"
)


def paper_numbers(tex: str) -> dict[str, dict[str, str]]:
    """{"fig": {number: label}, "sec": {number: title}, "eq": {number: label}} by rules N1–N3."""
    body = tex.split(r"\begin{document}", 1)[-1]
    figs: dict[str, str] = {}
    secs: dict[str, str] = {}
    eqs: dict[str, str] = {}
    counters = [0, 0, 0]
    token = re.compile(
        r"\\begin\{(?P<env>figure\*?|wrapfigure|equation|align|eqnarray)\}"
        r"|\\(?P<level>section|subsection|subsubsection)(?P<star>\*?)\{(?P<title>[^}]*)\}"
    )
    for m in token.finditer(body):
        if m.group("env") in ("figure", "figure*", "wrapfigure"):
            label = re.search(r"\\label\{([^}]*)\}", body[m.end() :])
            figs[str(len(figs) + 1)] = label.group(1) if label else ""
        elif m.group("env"):
            eqs[str(len(eqs) + 1)] = m.group("env")
        elif not m.group("star"):
            depth = ("section", "subsection", "subsubsection").index(m.group("level"))
            counters[depth] += 1
            counters[depth + 1 :] = [0] * (2 - depth)
            secs[".".join(str(c) for c in counters[: depth + 1])] = m.group("title")
    return {"fig": figs, "sec": secs, "eq": eqs}


def _kind(word: str) -> str:
    return "fig" if word.startswith("Fig") else ("eq" if word.startswith("Eq") else "sec")


def _group(text: str, start: int, end: int) -> str:
    """The parenthetical group around text[start:end], or its line (rule C2)."""
    depth, i = 0, start
    while i > 0:
        i -= 1
        if text[i] == ")":
            depth += 1
        elif text[i] == "(":
            if depth == 0:
                j, inner = end, 0
                while j < len(text) and not (text[j] == ")" and inner == 0):
                    inner += {"(": 1, ")": -1}.get(text[j], 0)
                    j += 1
                return text[i : j + 1]
            depth -= 1
        elif text[i] == "\n" and text[i - 1 : i + 1] == "\n\n":
            break
    line_start = text.rfind("\n", 0, start) + 1
    line_end = text.find("\n", end)
    return text[line_start : line_end if line_end >= 0 else len(text)]


def _sentence_before(text: str, start: int) -> str:
    """Text from the start of the sentence (or paragraph) up to ``start``: rule C3's context."""
    head = text[max(0, start - 300) : start]
    head = head.split("\n\n")[-1].split("|")[-1]  # a paragraph, a table cell
    cuts = [m.end() for m in re.finditer(r"(?<!Fig)(?<!Sec)(?<!e\.g)(?<!i\.e)(?<!Figs)(?<!Secs)\.\s", head)]
    return " ".join(head[cuts[-1] if cuts else 0 :].split())


def citations(text: str) -> list[tuple[str, list[str], str, str]]:
    """(kind, cited numbers, the matched text, the sentence before it) of every paper citation."""
    out = []
    for m in CITE.finditer(text):
        if any(w in _group(text, m.start(), m.end()) for w in OTHER_WORKS):
            continue
        nums = re.findall(NUMBER, m.group("nums"))
        out.append((_kind(m.group("kind")), nums, " ".join(m.group(0).split()), _sentence_before(text, m.start())))
    return out


def problems(text: str, numbers: dict[str, dict[str, str]]) -> list[str]:
    """What is wrong with the paper citations of ``text``: a number the source does not have (N1–N3),
    or the wrong number for a subject the test can tell (C3)."""
    out = []
    for kind, nums, cited, before in citations(text):
        have = numbers[kind]
        for n in nums:
            if n not in have:
                out.append(f"{cited!r}: the paper has no {kind} {n}")
        for k, subject, expected in SUBJECTS:
            if k == kind and re.search(subject, before) and expected not in nums:
                out.append(f"{cited!r} after {before[-60:]!r}: that is {kind} {expected} in the paper")
    return out


def _scanned_files() -> list[Path]:
    files: list[Path] = []
    for name in SCANNED:
        p = ROOT / name
        if p.is_file():
            files.append(p)
        elif p.is_dir():
            files.extend(f for f in sorted(p.rglob("*")) if f.is_file() and f.suffix in SUFFIXES)
    return files


@pytest.fixture(scope="module")
def numbers() -> dict[str, dict[str, str]]:
    if not PAPER.is_file():
        pytest.skip(f"the paper's LaTeX source is not at {PAPER} (the repository's ../shared/paper)")
    return paper_numbers(PAPER.read_text(encoding="utf-8"))


def test_the_source_numbers_as_the_rules_say(numbers: dict[str, dict[str, str]]) -> None:
    figs, secs = numbers["fig"], numbers["sec"]
    assert len(figs) == 13 and numbers["eq"] == {}
    assert figs["1"] == "fig:incubatorPhoto" and figs["5"] == "fig:model_uncertain_run"
    assert figs["7"] == "fig:uncertaintyAwareModels" and figs["10"] == "fig:architectureForErrorMeasurement"
    assert figs["11"] == "fig:box-plot_error_to_measurand" and figs["12"] == "fig:box-plot_uncertainties"
    assert figs["13"] == "fig:failureDetection"
    assert secs["2.1"] == "Uncertainty" and secs["4.3.1"] == "Consistent Behaviors"
    assert secs["5.2"] == "Managing Inconsistent Behaviors" and "4.4" not in secs and "3.3" not in secs


def test_the_checker_catches_the_known_errors(numbers: dict[str, dict[str, str]]) -> None:
    # the citations issue 27 found, as they were written
    bad = {
        "the fault and each alarm marked (paper Fig. 15).": "no fig 15",
        "Violin plot of the signed error at heater switches per approach (paper Fig. 12)": "fig 11",
        "Violin plot of U′ (reading σ), U (twin σ) and μ (fused σ) over all control ticks (paper Fig. 13)": "fig 12",
        "perceived T ± 2σ (the flow pipe) and the heater command (paper Fig. 7)": "fig 5",
        "the paper's error-measurement architecture, Fig. 11)": "fig 10",
        "* ``consistency`` (paper Sec. 4.3–4.4): degree": "no sec 4.4",
        "its standard uncertainty is 0.5 / √3 / √2 ≈ 0.204 (paper, Sec. 3.1)": "sec 4.1",
        "see Eq. 2": "no eq 2",
        "The bang-bang rule, classical and uncertainty-aware (Sec. 3.2)": "sec 2.2",
    }
    for text, why in bad.items():
        found = problems(text, numbers)
        assert any(why in p for p in found), (text, found)
    good = "(Sec. 4.1–4.2)\nFigs. 11, 12 and 13, Sec. 5.2\nthe ≈ 0.204 (paper Secs. 3.1, 4.1)\n(Montgomery, Sec. 9.1)"
    assert problems(good, numbers) == []
    assert [c[1] for c in citations(good)] == [["4.1", "4.2"], ["11", "12", "13"], ["5.2"], ["3.1", "4.1"]]


def test_every_citation_of_the_paper_is_right(numbers: dict[str, dict[str, str]]) -> None:
    found: list[str] = []
    n_cited = 0
    others = set()
    for f in _scanned_files():
        text = f.read_text(encoding="utf-8", errors="replace")
        n_cited += len(citations(text))
        others |= {w for w in OTHER_WORKS if w in text}
        found += [f"{f.relative_to(ROOT)}: {p}" for p in problems(text, numbers)]
    assert found == []
    assert n_cited >= 20  # the scan reads the citations at all
    assert others == set(OTHER_WORKS)  # no stale exception (rule C2)
