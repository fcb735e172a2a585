"""The docs' pages: every relative link of the Markdown pages points at a file and heading that
exist, and architecture.md's floors are test_layering's. The Sphinx build (`make docs`) is
tested in tests/systems/test_docs_build.py (it takes about 25 s)."""
from __future__ import annotations

import importlib.util
import re
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
DOCS = ROOT / "docs"

PAGES = sorted(DOCS.glob("*.md")) + [ROOT / "README.md", ROOT / "benchmarks" / "README.md"]


def _load(path: Path, name: str):
    spec = importlib.util.spec_from_file_location(name, path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


github_slug = _load(DOCS / "_ext" / "repo_links.py", "_docs_repo_links").github_slug   # myst's anchors too

_LINK = re.compile(r"(?<!!)\[[^\]]*\]\(([^)\s]+)\)|!\[[^\]]*\]\(([^)\s]+)\)")
_FENCE = re.compile(r"^(```|~~~).*?^\1", re.S | re.M)


def _anchors(page: Path) -> set[str]:
    text = _FENCE.sub("", page.read_text())
    return {github_slug(line.lstrip("#")) for line in text.splitlines() if re.match(r"#{1,6} ", line)}


def broken_links(pages: list[Path]) -> list[str]:
    """Every relative link (and #anchor) of `pages` that points at nothing, as `page: target`."""
    broken = []
    for page in pages:
        name = page.relative_to(ROOT) if page.is_relative_to(ROOT) else page.name
        text = _FENCE.sub("", page.read_text())
        for match in _LINK.finditer(text):
            target = match.group(1) or match.group(2)
            if re.match(r"[a-z]+:", target):          # http:, https:, mailto:
                continue
            path, _, anchor = target.partition("#")
            file = (page.parent / path).resolve() if path else page
            if not file.exists():
                broken.append(f"{name}: {target} (no such file)")
            elif anchor and file.suffix == ".md" and anchor not in _anchors(file):
                broken.append(f"{name}: {target} (no such heading)")
    return broken


def test_relative_links_point_at_files_and_headings():
    assert (ROOT / "benchmarks" / "README.md").exists()
    assert not broken_links(PAGES), "\n".join(broken_links(PAGES))


def architecture_floors() -> dict[str, float]:
    """Module prefix -> floor, from the floors table of docs/architecture.md ("Layout")."""
    floors = {}
    for line in (DOCS / "architecture.md").read_text().splitlines():
        row = re.match(r"\| (\d+(?:\.\d)?) \| ([^|]+) \|", line)
        if not row:
            continue
        folder = ""
        for item in re.findall(r"`([^`]+)`", row.group(2)):
            if "/" in item.rstrip("/"):
                folder, item = item.rsplit("/", 1)[0] + "/", item.rsplit("/", 1)[1]
            path = (folder + item).rstrip("/").removesuffix(".py")
            name = "drake_avic" if path == "__init__" else "drake_avic." + path.replace("/", ".")
            floors[name] = float(row.group(1))
    return floors


def test_the_floors_table_is_test_layering_s():
    floors = _load(ROOT / "tests" / "unit" / "test_layering.py", "_docs_layering").FLOORS
    expected = {name: float(floor) for name, floor in floors.items() if name != "drake_avic.core"}
    assert architecture_floors() == expected


def test_a_broken_link_is_found(tmp_path):
    page = tmp_path / "page.md"
    (tmp_path / "there.md").write_text("# There\n\n## A heading\n")
    page.write_text("[ok](there.md) [ok](there.md#a-heading) [ok](#here) [web](https://example.org)\n\n# Here\n\n"
                    "[gone](missing.md) [no heading](there.md#nowhere)\n\n```\n[in code](ignored.md)\n```\n")
    assert [line.split(": ", 1)[1] for line in broken_links([page])] == [
        "missing.md (no such file)", "there.md#nowhere (no such heading)"]
