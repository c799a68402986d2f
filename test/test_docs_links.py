"""Every relative link of the README, the changelog and docs/ points at something there.

Files must exist; a ``#fragment`` must name a heading of its page (GitHub's slugs:
lower case, punctuation dropped, spaces to hyphens).
"""

import re
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parent.parent
PAGES = [REPO / "README.md", REPO / "CHANGELOG.md", *sorted((REPO / "docs").glob("*.md"))]
LINK = re.compile(r"\]\(([^)\s]+)\)")
CODE = re.compile(r"```.*?```", re.S)


def _slug(heading: str) -> str:
    text = re.sub(r"[^\w\- ]", "", heading.strip().lower())
    return text.replace(" ", "-")


def _anchors(page: Path) -> set:
    text = CODE.sub("", page.read_text())
    return {_slug(m.group(1)) for m in re.finditer(r"^#+ (.+)$", text, re.M)}


def _links(page: Path):
    text = CODE.sub("", page.read_text())
    for target in LINK.findall(text):
        if not re.match(r"^[a-z]+:", target):
            yield target


@pytest.mark.parametrize("page", PAGES, ids=lambda p: str(p.relative_to(REPO)))
def test_relative_links_resolve(page):
    broken = []
    for target in _links(page):
        path, _, fragment = target.partition("#")
        where = (page.parent / path).resolve() if path else page
        if not where.exists():
            broken.append(target)
        elif fragment and where.suffix == ".md" and fragment not in _anchors(where):
            broken.append(target)
    assert not broken, f"{page.name}: {broken}"


def test_the_readme_stays_an_overview():
    assert len((REPO / "README.md").read_text().splitlines()) <= 300
    assert "make test" in (REPO / "README.md").read_text()  # what CI runs
