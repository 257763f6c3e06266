"""The repository explains itself: no citation a reader cannot open, and every design.md citation resolves.

Two rules over every tracked text file (``git ls-files``; binary files skipped):

- no citation of the background spec that is not in the repository, and no issue number of a tracker a
  reader cannot open; cite ``docs/design.md`` by section, or the paper (Gao, Li, Xiao, arXiv 2108.06728) by
  equation, or say the reason in words;
- every ``docs/design.md §N`` / ``§N.M`` cited anywhere (and every bare ``§`` reference inside
  docs/design.md itself) names a section heading that exists in docs/design.md.

The patterns are assembled from pieces so that this file does not match them itself.
"""

from __future__ import annotations

import re
import subprocess
from pathlib import Path

import pytest

CHECKOUT = Path(__file__).resolve().parent.parent
DESIGN = CHECKOUT / "docs" / "design.md"
DESIGN_NAME = "docs/design" + ".md"

_SPEC_NAME = "SP" + "EC"
_ISSUE_WORD = "iss" + "ue"
#: citation patterns: the spec by name (upper case: ``spec`` is an ordinary variable name), and issue
#: numbers in their usual spellings (any case).
FORBIDDEN: tuple[re.Pattern[str], ...] = (
    re.compile(r"\b" + _SPEC_NAME + r"\b"),
    re.compile(r"\b" + _ISSUE_WORD + r"s?\s*#?\s*\d+", re.IGNORECASE),  # a number, a list of them, or #number
    re.compile(r"\(" + _ISSUE_WORD + r"\b", re.IGNORECASE),  # a parenthesised reference
    re.compile(r"\bgithub\s+" + _ISSUE_WORD, re.IGNORECASE),
)
#: "docs/design.md §2.2, 2.4–2.7" / "docs/design.md §2.6, §2.8": the run of section numbers after the name.
CITATION = re.compile(re.escape(DESIGN_NAME) + r"\s*(§[0-9.,–\- §]*)")
#: one section number in such a run: after §, after ", " (a list) or after a dash (a range).
SECTION_NUMBER = re.compile(r"(?:(?<=§)|(?<=, )|(?<=–)|(?<=-))(\d+(?:\.\d+)?)")
#: bare references inside design.md itself; "docs/method.md §1(a)" points elsewhere.
BARE_REFERENCE = re.compile(r"(?<!method\.md )§(\d+(?:\.\d+)?)")
HEADING = re.compile(r"^#{2,3}\s+(\d+(?:\.\d+)?)\.?\s", re.MULTILINE)


def _tracked_text_files() -> dict[str, str]:
    """Path (relative, POSIX) → text of every tracked file that is text (no NUL byte, valid UTF-8)."""
    out = subprocess.run(["git", "ls-files", "-z"], cwd=CHECKOUT, capture_output=True, check=True).stdout
    files: dict[str, str] = {}
    for name in filter(None, out.decode().split("\0")):
        path = CHECKOUT / name
        if not path.is_file():  # deleted in the work tree, not yet committed
            continue
        data = path.read_bytes()
        if b"\0" in data[:8192]:
            continue
        try:
            files[name] = data.decode("utf-8")
        except UnicodeDecodeError:
            continue
    return files


@pytest.fixture(scope="module")
def tracked() -> dict[str, str]:
    return _tracked_text_files()


def _forbidden_hits(text: str) -> list[tuple[int, str]]:
    hits = []
    for number, line in enumerate(text.splitlines(), 1):
        if any(p.search(line) for p in FORBIDDEN):
            hits.append((number, line.strip()[:140]))
    return hits


def _design_sections() -> set[str]:
    return set(HEADING.findall(DESIGN.read_text(encoding="utf-8")))


def _cited_sections(text: str) -> list[str]:
    return [n for run in CITATION.findall(text) for n in SECTION_NUMBER.findall(run)]


def test_the_citation_patterns_catch_the_usual_spellings_and_spare_ordinary_words():
    s, i = _SPEC_NAME, _ISSUE_WORD
    caught = [f"{s} §2.6", f"{s}.md", f"the {s}'s range", f"{i} 14", f"({i} 12)", f"{i}s 9/13", f"GitHub {i} 5",
              f"{i.capitalize()} 15 §1", f"{i} #3"]
    spared = ["r.spec['push']", "for spec in specs", "the issue's wording", "an issue reported upstream"]
    assert [s for s in caught if not any(p.search(s) for p in FORBIDDEN)] == []
    assert [s for s in spared if any(p.search(s) for p in FORBIDDEN)] == []


def test_the_citation_parser_reads_lists_and_ranges_of_sections():
    text = f"({DESIGN_NAME} §2.2, 2.4–2.7) and ({DESIGN_NAME} §2.6, §2.8): {DESIGN_NAME} §2.9 T1, T2; §9 alone"
    assert _cited_sections(text) == ["2.2", "2.4", "2.7", "2.6", "2.8", "2.9"]


def test_no_tracked_file_cites_the_background_spec_or_an_issue_number(tracked):
    offenders = {
        name: _forbidden_hits(text) for name, text in tracked.items()
    }
    offenders = {name: hits for name, hits in offenders.items() if hits}
    assert offenders == {}, "cite docs/design.md or the paper, or give the reason in words:\n" + "\n".join(
        f"{name}:{n}: {line}" for name, hits in sorted(offenders.items()) for n, line in hits
    )


def test_every_cited_design_section_exists(tracked):
    sections = _design_sections()
    assert {"1", "2", "2.6", "2.9", "3", "4", "5", "6"} <= sections, sorted(sections)
    missing = {}
    n_citations = 0
    for name, text in tracked.items():
        cited = _cited_sections(text)
        if name == "docs/design.md":
            cited += BARE_REFERENCE.findall(text)
        n_citations += len(cited)
        if bad := sorted(set(cited) - sections):
            missing[name] = bad
    assert missing == {}, f"sections not in docs/design.md (headings: {sorted(sections, key=_key)}): {missing}"
    assert n_citations > 50  # the code and the docs do cite it: the parser found them


def _key(section: str) -> tuple[int, ...]:
    return tuple(int(p) for p in section.split("."))
