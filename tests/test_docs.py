"""The README is a front page whose set-up lines are what CI runs, and every link in it and in docs/ leads to a
file of the repository (#18 items 9 and 10): nobody who clones the project has ../shared."""

import re
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PAGES = [ROOT / "README.md", *sorted((ROOT / "docs").rglob("*.md"))]
# Pages other branches deliver (the lead merges them); the README links them already.
PENDING = {ROOT / "docs" / "security.md", ROOT / "docs" / "testing.md"}
LINK = re.compile(r"\]\(([^)\s]+)\)")


def test_the_readme_is_a_front_page_that_starts_with_what_ci_runs():
    lines = (ROOT / "README.md").read_text(encoding="utf-8").splitlines()
    assert len(lines) <= 250
    ci = [line for line in (ROOT / ".ci" / "run").read_text(encoding="utf-8").splitlines()
          if line.startswith("python3 -m venv")]
    assert lines[2] == "```bash" and lines[4] == ci[0]
    assert lines[3].startswith("python3 -m venv .venv") and lines[3].endswith(".venv/bin/afsp demo")


@pytest.mark.parametrize("page", PAGES, ids=lambda p: str(p.relative_to(ROOT)))
def test_links_lead_to_files_of_the_repository(page):
    text = page.read_text(encoding="utf-8")
    assert "../shared" not in text and "shared/DESIGN" not in text
    for target in LINK.findall(text):
        if target.startswith(("http://", "https://", "#", "mailto:")):
            continue
        path = (page.parent / target.split("#")[0]).resolve()
        assert path.exists() or path in PENDING, f"{page.relative_to(ROOT)} links to a missing {target}"


def test_every_committed_figure_is_listed_with_the_command_that_made_it():
    listing = (ROOT / "docs" / "figures" / "README.md").read_text(encoding="utf-8")
    for figure in (ROOT / "docs" / "figures").glob("*.png"):
        assert f"`{figure.name}`" in listing, figure.name
