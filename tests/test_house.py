"""The repository as a whole: self-contained documentation, static types."""

from __future__ import annotations

import re
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
SOURCES = (
    "companion",
    "sitl",
    "missions",
    "missionfile",
    "mavsign",
    "tests",
    "benchmarks",
    "scripts",
    "docs",
)


def _text_files() -> list[Path]:
    files = [ROOT / "README.md", ROOT / "pyproject.toml"]
    for top in SOURCES:
        files += [p for p in (ROOT / top).rglob("*") if p.suffix in (".py", ".md", ".toml") and p.is_file()]
    return [p for p in files if p.exists() and p.resolve() != Path(__file__).resolve()]


def test_nothing_cites_documents_outside_the_repository():
    """A clone has no ../shared: code, tests and docs cite docs/ (PAPER-MAP, PX4-BEHAVIOUR, RESULTS)."""
    outside = re.compile(r"\.\./shared|PAPER-NOTES|PX4-FACTS|DESIGN\.md|/work/")
    hits = [
        f"{p.relative_to(ROOT)}:{n}"
        for p in _text_files()
        for n, line in enumerate(p.read_text(errors="replace").splitlines(), 1)
        if outside.search(line)
    ]
    assert not hits, hits


def test_every_docs_citation_names_an_existing_document():
    cited = re.compile(r"docs/([A-Za-z0-9_-]+\.md)")
    missing = sorted(
        {
            f"{p.relative_to(ROOT)} cites docs/{m}"
            for p in _text_files()
            for m in cited.findall(p.read_text(errors="replace"))
            if not (ROOT / "docs" / m).exists()
        }
    )
    assert not missing, missing


@pytest.mark.slow
@pytest.mark.timeout(600)
def test_mypy_finds_no_errors():
    """[tool.mypy] in pyproject.toml: the whole tree, the pure cores strictly."""
    res = subprocess.run([sys.executable, "-m", "mypy"], cwd=ROOT, capture_output=True, text=True)
    assert res.returncode == 0, res.stdout[-4000:] + res.stderr[-2000:]
