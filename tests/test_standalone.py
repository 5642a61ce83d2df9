"""The repository stands on its own (docs/style.md, habits 11 and 13).

- No tracked file cites the team's notes kept outside the repository (the design, paper, style and robot-data
  notes, or their directory): what the code cites lives in docs/ (docs/design.md, docs/method.md, docs/style.md,
  docs/robot.md) and is cited there.
- Every ``docs/<page>.md`` a tracked file names exists, and so does every source path (``deploy/run/topology.py``,
  ``deploy/run/zenoh/``) the docs and the packages name (the dated logs of docs/journal/ are history: exempt).
- Every section cited as ``docs/<page>.md, "Section"`` (or ``docs/<page>.md ("Section"``) is a heading of that page
  (its heading starts with the words cited), so renaming a heading shows every citation to fix.
- No package module narrates history ("issue NN", "seen in CI"): comments and docstrings say what the code does
  and why; the history is in git and docs/journal/.
"""

from __future__ import annotations

import re
import subprocess
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("common", "rt_arm", "base_host", "sim_plant", "deploy")
#: the notes' file names, spelled in pieces so that this file does not cite them itself
OUTSIDE = (*(n + ".md" for n in ("DESIGN", "PAPER", "STYLE", "PUMA" + "560")), "../" + "shared",
           "seed-paper" + "-ocr")
OUTSIDE_RE = re.compile("|".join(re.escape(n) for n in OUTSIDE))
HISTORY_RE = re.compile(r"\bissues? #?\d+|\bseen in CI\b", re.IGNORECASE)
DOC_RE = re.compile(r"\bdocs/([\w/-]+\.md)\b")
#: a path into the tree, e.g. ``deploy/run/topology.py`` or ``deploy/run/zenoh/``
SOURCE_RE = re.compile(r"(?<![\w/.])((?:" + "|".join(PACKAGES + ("tests",)) + r")/[\w/.-]*\w/?)")
#: ``docs/<page>.md, "Section"`` or ``docs/<page>.md ("Section"``, across line breaks and comment markers
SECTION_RE = re.compile(r'docs/([\w/-]+\.md)[,:]?\s*\(?"([A-Z`][^"]{2,80})"')
SOURCE_EXT = {".py", ".md", ".toml", ".json5", ".json", ".txt"}


def tracked() -> list[Path]:
    """The repository's tracked text files (git's index; without git, every file outside .git and .venv)."""
    try:
        out = subprocess.run(["git", "ls-files", "-z"], cwd=ROOT, capture_output=True, check=True).stdout
        paths = [ROOT / p for p in out.decode().split("\0") if p]
    except (OSError, subprocess.CalledProcessError):
        paths = [p for p in ROOT.rglob("*") if p.is_file() and not {".git", ".venv"} & set(p.parts)]
    return [p for p in paths if p.is_file() and p.suffix not in {".png", ".rrd", ".mcap"}]


def text(p: Path) -> str:
    return p.read_text(encoding="utf-8", errors="replace")


def hits(pattern: re.Pattern[str], files: list[Path]) -> list[str]:
    """``path:line: text`` of every line of ``files`` that matches."""
    found = []
    for p in files:
        for n, line in enumerate(text(p).splitlines(), 1):
            if pattern.search(line):
                found.append(f"{p.relative_to(ROOT)}:{n}: {line.strip()[:100]}")
    return found


@pytest.fixture(scope="module")
def files() -> list[Path]:
    fs = tracked()
    assert len(fs) > 50, "the repository's files were not found"
    return fs


def test_nothing_cites_notes_outside_the_repository(files):
    found = hits(OUTSIDE_RE, files)
    assert not found, "cite docs/ instead (docs/design.md, method.md, style.md, robot.md):\n" + "\n".join(found)


def test_cited_doc_pages_exist(files):
    missing = set()
    for p in files:
        for m in DOC_RE.finditer(text(p)):
            if not (ROOT / "docs" / m.group(1)).is_file():
                missing.add(f"{p.relative_to(ROOT)}: docs/{m.group(1)}")
    assert not missing, "cited pages that do not exist:\n" + "\n".join(sorted(missing))


def cited_sources(text_: str) -> set[str]:
    """The file and directory paths into the tree that ``text_`` names (module attributes like
    ``deploy/soak/runner.CHECKS`` and globs are not paths)."""
    out = set()
    for m in SOURCE_RE.finditer(text_):
        path = m.group(1)
        last = path.rstrip("/").rsplit("/", 1)[-1]
        if "." in last and Path(last).suffix not in SOURCE_EXT:
            continue
        out.add(path)
    return out


def test_cited_source_paths_exist(files):
    citing = [p for p in files if p.relative_to(ROOT).parts[0] in (*PACKAGES, "docs", "README.md")
              and "journal" not in p.relative_to(ROOT).parts]
    missing = sorted(f"{p.relative_to(ROOT)}: {s}" for p in citing for s in cited_sources(text(p))
                     if not (ROOT / s).exists())
    assert not missing, "cited paths that do not exist (moved? cite the new place):\n" + "\n".join(missing)


def headings(page: Path) -> list[str]:
    return [line.lstrip("#").strip() for line in text(page).splitlines() if line.startswith("#")]


def cited_sections(text_: str) -> set[tuple[str, str]]:
    """(page, section) of every ``docs/<page>.md, "Section"`` in ``text_``, line breaks and comment markers
    (``#``, ``#:``, ``//``) between the words taken out."""
    flat = re.sub(r"\s*\n\s*(?:#:?|//)?\s*", " ", text_)
    return {(m.group(1), m.group(2)) for m in SECTION_RE.finditer(flat)}


def test_cited_sections_exist(files):
    citing = [p for p in files if p.relative_to(ROOT).parts[0] in (*PACKAGES, "tests", "docs", "README.md")
              and "journal" not in p.relative_to(ROOT).parts and p.suffix in SOURCE_EXT
              and p != Path(__file__).resolve()]  # this file's examples are not citations
    missing = []
    for p in citing:
        for page, section in sorted(cited_sections(text(p))):
            target = ROOT / "docs" / page
            if target.is_file() and not any(h.startswith(section) for h in headings(target)):
                missing.append(f"{p.relative_to(ROOT)}: docs/{page}, \"{section}\"")
    assert not missing, "cited sections that are no heading of their page:\n" + "\n".join(missing)


def test_no_history_notes_in_package_modules(files):
    pkg = [p for p in files if p.relative_to(ROOT).parts[0] in PACKAGES]
    assert any(p.name == "node.py" for p in pkg)
    found = hits(HISTORY_RE, pkg)
    assert not found, "say what the code does and why; history goes in git and docs/journal/:\n" + "\n".join(found)


def test_the_patterns_catch_what_they_are_for():
    """The checks can fail: each pattern matches the kind of line it exists to refuse."""
    assert OUTSIDE_RE.search("(" + "DESIGN" + ".md, \"Safety behaviour\")")
    assert OUTSIDE_RE.search("kept beside this repository as `../" + "shared/`")
    assert not OUTSIDE_RE.search("(docs/design.md, \"Safety behaviour\")")
    assert HISTORY_RE.search("# the laser localisation (" + "issue 14)")
    assert HISTORY_RE.search("(seen in " + "CI: s = 0.438)")
    assert HISTORY_RE.search("Issues 13 and 10")
    assert not HISTORY_RE.search("an issue with the link")
    assert cited_sources("see `deploy/run/topology.py`, deploy/run/zenoh/ and deploy/soak/runner.CHECKS") == {
        "deploy/run/topology.py", "deploy/run/zenoh/"}
    assert cited_sections('(docs/design.md, "Safety\n    #: behaviour"; docs/method.md ("Frames and notation")') == {
        ("design.md", "Safety behaviour"), ("method.md", "Frames and notation")}
