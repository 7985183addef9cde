"""The repository stands alone: no file cites a document that is not in it.

Every file under :data:`SCANNED` is read as text, line by line. A line fails when it

- mentions one of the developers' shared folders (:data:`OUTSIDE`), which are not part
  of the repository, or
- cites a Markdown file (``MODELS.md``, ``docs/CLINICAL.md#codes``, ``../README.md``)
  that does not resolve to a file in the repository, or names an anchor that is not a
  heading of that file.

A bare name is looked up in ``docs/``, the repository root and the citing file's folder;
a name with a folder relative to the repository root and to the citing file's folder.
Addresses with a scheme (``https://...``) link elsewhere and are not citations. Only the
generated, git-ignored output listed in :data:`GENERATED_DIRS`, :data:`GENERATED_PATHS`
and :data:`GENERATED_SUFFIXES` is not read.
"""

from __future__ import annotations

import re
from functools import cache
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
SCANNED = ("backend", "sim", "tests", "migrations", "frontend/src", "docs", "README.md")
#: generated output inside the scanned folders, ignored by git (see .gitignore)
GENERATED_DIRS = frozenset(
    {"__pycache__", ".mypy_cache", ".ruff_cache", ".pytest_cache", "node_modules"}
)
GENERATED_PATHS = ("backend/static",)  # the built dashboard (make ui)
GENERATED_SUFFIXES = (".pyc",)
#: folders outside the repository, spelled in pieces so that this file does not name them
OUTSIDE = tuple("/".join(("shared", name)) for name in ("docs", "seeds"))

URL = re.compile(r"[A-Za-z][\w+.-]*://\S+")
MD_CITATION = re.compile(r"(?P<path>[\w./-]*[\w-]\.md)(?!\w)(?:#(?P<anchor>[\w-]+))?")
HEADING = re.compile(r"^#{1,6}\s+(?P<text>.+?)\s*#*\s*$")


def scanned_files() -> list[Path]:
    """Every file under :data:`SCANNED` except generated output, sorted."""
    out: list[Path] = []
    for name in SCANNED:
        top = ROOT / name
        for path in [top] if top.is_file() else sorted(top.rglob("*")):
            rel = path.relative_to(ROOT)
            if not path.is_file() or path.suffix in GENERATED_SUFFIXES:
                continue
            if GENERATED_DIRS.intersection(rel.parts):
                continue
            if any(rel.as_posix().startswith(prefix + "/") for prefix in GENERATED_PATHS):
                continue
            out.append(path)
    return out


def slug(heading: str) -> str:
    """The anchor GitHub gives a heading: lower case, punctuation dropped, spaces to hyphens."""
    return re.sub(r"[^\w\- ]", "", heading.strip().lower()).replace(" ", "-")


@cache
def anchors(path: Path) -> frozenset[str]:
    """Anchors of the Markdown headings of ``path`` (headings in code fences do not count)."""
    found: set[str] = set()
    fenced = False
    for line in path.read_text(encoding="utf-8", errors="replace").splitlines():
        if line.lstrip().startswith("```"):
            fenced = not fenced
        elif not fenced and (m := HEADING.match(line)):
            found.add(slug(m["text"]))
    return frozenset(found)


def resolve(cited: str, source: Path) -> Path | None:
    """The repository file a citation in ``source`` points to, or ``None``."""
    bases = (ROOT, source.parent) if "/" in cited else (ROOT / "docs", ROOT, source.parent)
    for base in bases:
        candidate = (base / cited).resolve()
        if candidate.is_file() and candidate.is_relative_to(ROOT):
            return candidate
    return None


def problems(text: str, source: Path) -> list[str]:
    """What is wrong with the citations in ``text``, the contents of ``source``."""
    rel = source.relative_to(ROOT).as_posix()
    out: list[str] = []
    for number, line in enumerate(text.splitlines(), start=1):
        for folder in OUTSIDE:
            if folder in line:
                out.append(f"{rel}:{number}: mentions {folder}/, which is outside the repository")
        for m in MD_CITATION.finditer(URL.sub(" ", line)):
            target = resolve(m["path"], source)
            if target is None:
                out.append(f"{rel}:{number}: cites {m['path']}, which is not in the repository")
            elif m["anchor"] and m["anchor"] not in anchors(target):
                out.append(
                    f"{rel}:{number}: cites {m['path']}#{m['anchor']}, "
                    f"but {target.relative_to(ROOT).as_posix()} has no such heading"
                )
    return out


def test_every_scanned_folder_exists() -> None:
    missing = [name for name in SCANNED if not (ROOT / name).exists()]
    assert not missing, f"renamed or removed, so no longer checked: {missing}"


def test_no_file_cites_a_document_outside_the_repository() -> None:
    files = scanned_files()
    assert len(files) > 50  # the walk found the sources
    found = [
        problem
        for path in files
        for problem in problems(path.read_text(encoding="utf-8", errors="replace"), path)
    ]
    assert not found, "citations that do not resolve inside the repository:\n" + "\n".join(found)


def test_the_check_finds_what_it_should() -> None:
    source = ROOT / "sim" / "example.py"
    ok = [
        "see docs/MODELS.md#muscle-model and MODELS.md",
        "see ../README.md and docs/CLINICAL.md#codes",
        "see https://example.org/NOPE.md",
    ]
    assert problems("\n".join(ok), source) == []
    bad = [
        "see " + "NOPE" + ".md",
        "see docs/MODELS.md#" + "no-such-heading",
        "see ../" + "/".join(("shared", "docs")) + "/x",
        "see " + "docs/" + "NOPE" + ".md#codes",
    ]
    found = problems("\n".join(bad), source)
    assert [p.split(":")[1] for p in found] == ["1", "2", "3", "4"], found


def test_slug_is_the_github_anchor() -> None:
    assert slug("Muscle model") == "muscle-model"
    assert slug("3-D arm") == "3-d-arm"
    assert slug("What a progress report shows") == "what-a-progress-report-shows"
    assert slug("`sim.ilc` (laws)") == "similc-laws"
