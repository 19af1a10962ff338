"""The user documentation: a README a newcomer reads to the end, and links that lead somewhere.

The README is at most 250 lines; every relative link of README.md and docs/*.md names a file of the
repository, and a ``#anchor`` names a heading of its target, as GitHub makes a heading's anchor.
"""

import re
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
README_MAX_LINES = 250
#: A Markdown link or image, ``[text](target)`` or ``![alt](target "title")``; the target without spaces.
LINK = re.compile(r"!?\[(?:[^\[\]]|\[[^\]]*\])*\]\(\s*<?([^)\s>]+)>?(?:\s+\"[^\"]*\")?\s*\)")
FENCE = re.compile(r"^\s*(```|~~~)")


def documents():
    """README.md and every docs/*.md, as paths."""
    return [REPO / "README.md", *sorted((REPO / "docs").glob("*.md"))]


def prose_lines(text):
    """The lines of a Markdown text outside fenced code blocks, with inline code spans blanked.

    Parameters
    ----------
    text : str
        A Markdown document.

    Returns
    -------
    list of (int, str)
        (1-based line number, line) for each line outside a fence.
    """
    out, fenced = [], False
    for number, line in enumerate(text.splitlines(), start=1):
        if FENCE.match(line):
            fenced = not fenced
            continue
        if not fenced:
            out.append((number, re.sub(r"`[^`]*`", lambda m: "x" * len(m.group(0)), line)))
    return out


def slug(heading):
    """GitHub's anchor of a heading's text: lower case, punctuation dropped, spaces as hyphens.

    Parameters
    ----------
    heading : str
        The heading's text without its ``#`` marks (inline code, links and emphasis allowed).

    Returns
    -------
    str
    """
    text = re.sub(r"\[([^\]]*)\]\([^)]*\)", r"\1", heading)  # a link's text
    text = text.strip().lower()
    text = re.sub(r"[^\w\- ]", "", text)
    return text.replace(" ", "-")


def anchors(path):
    """Every anchor GitHub gives the headings of a Markdown file (a repeated one gets -1, -2, ...)."""
    seen, out = {}, set()
    text = path.read_text(encoding="utf-8")
    fenced = False
    for line in text.splitlines():
        if FENCE.match(line):
            fenced = not fenced
            continue
        match = re.match(r"^#{1,6}\s+(.*?)\s*#*\s*$", line)
        if fenced or not match:
            continue
        base = slug(match.group(1))
        count = seen.get(base, 0)
        seen[base] = count + 1
        out.add(base if count == 0 else f"{base}-{count}")
    return out


def broken_links(path):
    """The relative links of a Markdown file that name no file, or no heading of their file.

    Parameters
    ----------
    path : pathlib.Path
        A Markdown file of the repository.

    Returns
    -------
    list of str
        ``file:line: target (why)`` for each broken link; empty when every one resolves.
    """
    broken = []
    text = path.read_text(encoding="utf-8")
    for number, line in prose_lines(text):
        for target in LINK.findall(line):
            if re.match(r"^[a-z][a-z0-9+.-]*:", target):  # https:, mailto:, ...
                continue
            file_part, _, anchor = target.partition("#")
            where = f"{path.relative_to(REPO)}:{number}: {target}"
            resolved = (path.parent / file_part).resolve() if file_part else path
            if not resolved.exists():
                broken.append(f"{where} (no such file)")
            elif not str(resolved).startswith(str(REPO)):
                broken.append(f"{where} (outside the repository)")
            elif anchor and resolved.suffix == ".md" and anchor not in anchors(resolved):
                broken.append(f"{where} (no heading with this anchor)")
    return broken


def test_the_readme_is_at_most_250_lines():
    lines = (REPO / "README.md").read_text(encoding="utf-8").splitlines()
    assert len(lines) <= README_MAX_LINES, f"README.md has {len(lines)} lines"


@pytest.mark.parametrize("path", documents(), ids=lambda p: str(p.relative_to(REPO)))
def test_every_relative_link_resolves(path):
    assert not broken_links(path)


def test_the_link_check_can_fail(tmp_path, monkeypatch):
    """A missing file, a missing heading and a link inside code: the first two found, the third not."""
    monkeypatch.setattr(f"{__name__}.REPO", tmp_path)
    (tmp_path / "docs").mkdir()
    (tmp_path / "docs" / "a.md").write_text("# A page\n\n## The `[fit]` table\n\n## Twice\n\n## Twice\n")
    page = tmp_path / "README.md"
    page.write_text(
        "See [a](docs/a.md#the-fit-table), [b](docs/a.md#twice-1), ![p](docs/a.md).\n"
        "Broken: [c](docs/missing.md), [d](docs/a.md#no-such-heading), [e](#nowhere).\n"
        "```\n[f](not/checked.md)\n```\nand `[g](not/checked/either.md)`; [h](https://example.org).\n"
    )
    found = broken_links(page)
    assert [f.split(": ", 1)[1] for f in found] == [
        "docs/missing.md (no such file)",
        "docs/a.md#no-such-heading (no heading with this anchor)",
        "#nowhere (no heading with this anchor)",
    ]


def test_the_seed_is_named_by_its_file_name():
    """The seed is not in the repository: the docs name its file, never a path of the machine it came from."""
    for path in documents():
        assert "shared/seed" not in path.read_text(encoding="utf-8"), path
