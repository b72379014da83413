"""The README and the docs site: what a newcomer meets first stays short, true and in one place.

`mkdocs build --strict` (in `.ci/run`) checks the site's own links, pages and docstrings; these
tests check what it cannot see: the README (outside the site), the CI script, the pictures' sizes,
that the navigation lists every page, and that the user docs cite no issue numbers.
"""

from __future__ import annotations

import importlib.util
import pathlib
import re

import pytest

ROOT = pathlib.Path(__file__).resolve().parents[1]
README = ROOT / "README.md"
DOCS = ROOT / "docs"
MAX_README_LINES = 400
MAX_IMAGE_BYTES = 300 * 1024
# the README's test command, which .ci/run must run verbatim
TEST_COMMAND = (
    "python3 -m venv .venv && . .venv/bin/activate && pip install -e '.[dev]' && ruff check . "
    "&& ruff format --check . && pytest"
)
DEMO_COMMAND = "python3 -m venv .venv && . .venv/bin/activate && pip install -e . && gazelayer demo"
_LINK = re.compile(r"\]\(([^)\s]+)\)")
_ISSUE = re.compile(r"\bissues? \d+", re.IGNORECASE)


def _readme() -> str:
    return README.read_text(encoding="utf-8")


def _local_links(text: str) -> list[str]:
    """Relative link and image targets of a markdown text, without their #anchors."""
    targets = [m.group(1).split("#")[0] for m in _LINK.finditer(text)]
    return [t for t in targets if t and not re.match(r"^[a-z]+:", t)]


def _user_pages() -> list[pathlib.Path]:
    """Every markdown page of the site (the changelog page only includes CHANGELOG.md)."""
    return sorted(p for p in DOCS.rglob("*.md") if p.name != "changelog.md")


def test_the_readme_is_short():
    assert len(_readme().splitlines()) <= MAX_README_LINES


def test_the_readme_opens_with_the_two_commands():
    text = _readme()
    first_block = text.split("```bash", 1)[1].split("```", 1)[0]
    assert DEMO_COMMAND in first_block
    assert TEST_COMMAND in first_block


def test_ci_runs_the_readme_test_command_verbatim_and_builds_the_docs():
    ci = (ROOT / ".ci" / "run").read_text(encoding="utf-8")
    assert TEST_COMMAND in ci.splitlines()
    assert "mkdocs build --strict" in ci


def test_every_local_link_of_the_readme_exists():
    missing = [t for t in _local_links(_readme()) if not (ROOT / t).exists()]
    assert missing == []


def test_the_readme_pictures_are_small_pngs_under_docs_images():
    images = re.findall(r"!\[[^\]]*\]\(([^)\s]+)\)", _readme())
    assert len(images) >= 3
    for image in images:
        path = ROOT / image
        assert path.parent == DOCS / "images", image
        assert path.suffix == ".png", image
        assert path.stat().st_size < MAX_IMAGE_BYTES, image


def test_every_picture_of_the_site_is_small():
    sizes = {p.name: p.stat().st_size for p in (DOCS / "images").iterdir()}
    assert sizes and all(size < MAX_IMAGE_BYTES for size in sizes.values()), sizes


def test_the_navigation_lists_every_page_once():
    mkdocs = (ROOT / "mkdocs.yml").read_text(encoding="utf-8")
    nav = mkdocs.split("\nnav:\n", 1)[1]
    listed = re.findall(r"^\s*- (?:[^:\n]+: )?(\S+\.md)\s*$", nav, re.MULTILINE)
    assert len(listed) == len(set(listed))
    pages = {p.relative_to(DOCS).as_posix() for p in DOCS.rglob("*.md")}
    assert set(listed) == pages


def test_the_user_docs_cite_no_issue_numbers():
    cited = {
        str(p.relative_to(ROOT)): _ISSUE.findall(p.read_text(encoding="utf-8"))
        for p in [README, *_user_pages()]
    }
    assert {name: found for name, found in cited.items() if found} == {}


def test_the_changelog_page_is_the_changelog():
    assert (DOCS / "changelog.md").read_text(encoding="utf-8").strip() == '--8<-- "CHANGELOG.md"'
    assert (ROOT / "CHANGELOG.md").read_text(encoding="utf-8").startswith("# Changelog\n")


def _hook():
    spec = importlib.util.spec_from_file_location("rst_roles", DOCS / "_hooks" / "rst_roles.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


@pytest.mark.parametrize(
    ("html", "shown"),
    [
        (":func:<code>estimate_focus</code>", "<code>estimate_focus</code>"),
        (
            "see :class:<code>Scene</code> and :py:meth:<code>a.b</code>",
            "see <code>Scene</code> and <code>a.b</code>",
        ),
        ("a ratio 1:2 and <code>x:y</code>", "a ratio 1:2 and <code>x:y</code>"),
    ],
)
def test_the_api_pages_drop_the_docstrings_rst_roles(html, shown):
    assert _hook().on_page_content(html) == shown


def _rules_rank() -> dict[str, float]:
    """``tests/test_import_rules.py``'s table: the stage rank of each top-level module."""
    spec = importlib.util.spec_from_file_location("rules", ROOT / "tests" / "test_import_rules.py")
    rules = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(rules)
    return rules.RANK


def _design_module_map() -> dict[str, float]:
    """The rank of every module the design's module map names (its second column's code spans)."""
    design = (DOCS / "design.md").read_text(encoding="utf-8")
    table = design.split("## Module map", 1)[1].split("\n## ", 1)[0]
    ranks = {}
    for line in table.splitlines():
        cells = [c.strip() for c in line.strip().strip("|").split("|")]
        if len(cells) < 3 or not re.fullmatch(r"[−-]?\d+(\.\d+)?", cells[0]):
            continue
        for name in re.findall(r"`([a-z_.]+)`", cells[1]):
            ranks[name] = float(cells[0].replace("−", "-"))
    return ranks


def test_the_design_module_map_is_the_import_rules_rank_table():
    assert _design_module_map() == {name: float(rank) for name, rank in _rules_rank().items()}


def test_every_ranked_module_has_an_api_page():
    documented = {
        m.group(1).split(".")[0]
        for page in (DOCS / "api").glob("*.md")
        for m in re.finditer(r"^::: gazelayer\.([a-z_.]+)", page.read_text(encoding="utf-8"), re.M)
    }
    # the command line is documented by its --help and the manual, not by an API page
    missing = {name for name in _rules_rank() if "." not in name and name != "cli"} - documented
    assert missing == set()
