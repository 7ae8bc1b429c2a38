"""The documentation stays inside the repository: every relative link resolves here."""

from __future__ import annotations

import re
from pathlib import Path

from conftest import REPO_ROOT

LINK = re.compile(r"\]\(([^)#\s]+)(?:#[^)]*)?\)")


def _relative_links(doc: Path) -> list[str]:
    return [
        t for t in LINK.findall(doc.read_text()) if "://" not in t and not t.startswith("mailto:")
    ]


def test_every_relative_link_of_the_docs_resolves_inside_the_repository() -> None:
    docs = [REPO_ROOT / "README.md", *sorted(REPO_ROOT.glob("*/*.md"))]
    assert REPO_ROOT / "core" / "MODEL.md" in docs
    for doc in docs:
        for target in _relative_links(doc):
            path = (doc.parent / target).resolve()
            assert path.is_relative_to(REPO_ROOT), f"{doc.name} links outside: {target}"
            assert path.exists(), f"{doc.name}: broken link {target}"


def test_the_readme_links_the_projects_own_model() -> None:
    assert "core/MODEL.md" in _relative_links(REPO_ROOT / "README.md")
