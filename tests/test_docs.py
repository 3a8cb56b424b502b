"""The front door and the docs link only to what exists: every relative link of README.md and
docs/*.md names a file of the checkout, and every #anchor into a Markdown page one of its
headings (GitHub's slugs)."""

import re
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
LINK = re.compile(r"(?<!!)\[[^\]]*\]\(([^)\s]+)\)")


def slugs(text: str) -> set[str]:
    """GitHub's anchors of a page's headings: lower case, punctuation dropped, spaces as
    hyphens, a repeated heading numbered."""
    out, seen = set(), {}
    for line in re.sub(r"```.*?```", "", text, flags=re.S).splitlines():
        m = re.match(r"^#{1,6}\s+(.*)$", line)
        if m:
            slug = re.sub(r"[^\w\- ]", "", m.group(1).strip().lower()).replace(" ", "-")
            n = seen.get(slug, 0)
            seen[slug] = n + 1
            out.add(slug if n == 0 else f"{slug}-{n}")
    return out


def broken_links(page: Path) -> list[str]:
    bad = []
    for target in LINK.findall(re.sub(r"```.*?```", "", page.read_text(), flags=re.S)):
        if re.match(r"^[a-z]+:", target):                  # https:, mailto:
            continue
        path, _, anchor = target.partition("#")
        dest = (page.parent / path).resolve() if path else page
        if not dest.exists():
            bad.append(f"{target}: no such file")
        elif anchor and dest.suffix == ".md" and anchor not in slugs(dest.read_text()):
            bad.append(f"{target}: no such heading")
    return bad


def test_every_link_of_the_readme_and_the_docs_resolves():
    pages = [ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md"))]
    bad = {p.name: b for p in pages if (b := broken_links(p))}
    assert not bad, bad


def test_the_link_check_says_no_to_a_missing_file_and_a_missing_heading(tmp_path):
    (tmp_path / "other.md").write_text("# A page\n\n## Its one section\n")
    page = tmp_path / "page.md"
    page.write_text("[ok](other.md#its-one-section) [ok](#here) [web](https://example.org)\n\n## Here\n"
                    "[gone](missing.md) [no heading](other.md#another-section)\n"
                    "```\n[in code](not-checked.md)\n```\n")
    assert broken_links(page) == ["missing.md: no such file", "other.md#another-section: no such heading"]
