"""Every ``design §N`` cited in the code, tests, benchmarks, examples and README names a
section of docs/design.md that exists (a heading ``## N.``, ``### N`` or ``#### N``)."""

from __future__ import annotations

import re
from pathlib import Path

ROOT = Path(__file__).parents[1]
SOURCES = ("src", "tests", "bench", "examples", "scripts")
SUFFIXES = {".py", ".c", ".sh", ".toml", ".md"}
NUMBER = r"\d+(?:\.\d+)*"
# "design §2.7", "design.md §13", and the sections chained to one: "design §2.3, §9 and §11.2"
CITATION = re.compile(
    rf"design(?:\.md)?,?\s+§\s?({NUMBER}(?:(?:,|;|\s+and|\s+or)\s+§\s?{NUMBER})*)")
HEADING = re.compile(rf"^#{{2,4}}\s+({NUMBER})\.?\s", re.M)


def _files() -> list[Path]:
    files = [ROOT / "README.md"]
    for folder in SOURCES:
        files += [p for p in (ROOT / folder).rglob("*") if p.suffix in SUFFIXES and p.is_file()]
    return [p for p in files if p != Path(__file__).resolve() and ".venv" not in p.parts]


def cited() -> dict[str, list[str]]:
    """Section number → the files that cite it."""
    out: dict[str, list[str]] = {}
    for path in _files():
        text = re.sub(r"\s+", " ", path.read_text(encoding="utf-8", errors="replace"))
        for match in CITATION.finditer(text):
            for number in re.findall(NUMBER, match.group(1)):
                out.setdefault(number, []).append(str(path.relative_to(ROOT)))
    return out


def test_every_cited_design_section_exists() -> None:
    sections = set(HEADING.findall((ROOT / "docs" / "design.md").read_text(encoding="utf-8")))
    citations = cited()
    assert len(citations) > 50            # the pattern finds the citations at all
    missing = {n: sorted(set(files)) for n, files in citations.items() if n not in sections}
    assert not missing, f"design sections cited but absent: {missing}"


def test_a_missing_section_is_caught() -> None:
    text = "see design §2.7, §99.1 and §13"
    numbers = [n for m in CITATION.finditer(text) for n in re.findall(NUMBER, m.group(1))]
    assert numbers == ["2.7", "99.1", "13"]
