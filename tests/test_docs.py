"""The documents' links: every relative markdown link in README.md, docs/**/*.md and policies/**/*.md resolves to
an existing file or folder, and no tracked text file points into the workspace outside the repository."""

import os
import pathlib
import re
import subprocess

import pytest

ROOT = pathlib.Path(__file__).resolve().parent.parent
OUTSIDE = os.path.join(os.pardir, "shared", "")  # the workspace folder beside a checkout, which a clone lacks
LINK = re.compile(r"!?\[[^\]]*\]\(\s*<?([^)\s>]+)>?(?:\s+\"[^\"]*\")?\s*\)")
FENCE = re.compile(r"^(```|~~~)")


def _documents() -> list[pathlib.Path]:
    docs = [ROOT / "README.md"]
    docs += sorted((ROOT / "docs").rglob("*.md"))
    docs += sorted((ROOT / "policies").rglob("*.md"))
    return [p for p in docs if p.is_file()]


def _links(path: pathlib.Path) -> list[tuple[int, str]]:
    """(line, target) of every markdown link outside fenced code blocks and inline code; a link's text may
    span lines."""
    kept, fenced = [], False
    for line in path.read_text(encoding="utf-8").splitlines():
        if FENCE.match(line.lstrip()):
            fenced = not fenced
            kept.append("")
            continue
        kept.append("" if fenced else re.sub(r"`[^`]*`", lambda m: " " * len(m.group(0)), line))
    text = "\n".join(kept)
    return [(text.count("\n", 0, m.start()) + 1, m.group(1)) for m in LINK.finditer(text)]


def _is_relative(target: str) -> bool:
    return not re.match(r"^[a-zA-Z][a-zA-Z0-9+.-]*:", target) and not target.startswith(("#", "/"))


def test_there_are_documents_and_links():
    docs = _documents()
    assert ROOT / "README.md" in docs and ROOT / "docs" / "design.md" in docs
    assert sum(len(_links(p)) for p in docs) > 20


@pytest.mark.parametrize("path", _documents(), ids=lambda p: str(p.relative_to(ROOT)))
def test_relative_links_resolve(path):
    bad = []
    for n, target in _links(path):
        if not _is_relative(target):
            continue
        file = target.split("#", 1)[0].split("?", 1)[0]
        if file and not (path.parent / file).exists():
            bad.append(f"{path.relative_to(ROOT)}:{n}: {target}")
    assert not bad, "broken links:\n" + "\n".join(bad)


def test_the_link_pattern_reads_links(tmp_path):
    doc = tmp_path / "d.md"
    doc.write_text("see [a](a.md) and ![b](img/b.png \"t\")\n```\n[c](not-a-link.md)\n```\n`[d](code.md)` [e](http://x/y)\n"
                   "[f\ng](two/lines.md)\n")
    assert _links(doc) == [(1, "a.md"), (1, "img/b.png"), (5, "http://x/y"), (6, "two/lines.md")]


def _tracked_files() -> list[pathlib.Path]:
    try:
        names = subprocess.run(["git", "ls-files", "-z"], cwd=ROOT, capture_output=True, check=True).stdout
    except (OSError, subprocess.CalledProcessError):
        pytest.skip("not a git checkout")
    return [ROOT / n for n in names.decode().split("\0") if n]


def test_no_tracked_text_file_points_outside_the_repository():
    bad = []
    for path in _tracked_files():
        if not path.is_file() or path.is_symlink():
            continue
        data = path.read_bytes()
        if b"\0" in data[:8192]:
            continue  # binary (checkpoints, images, videos)
        if OUTSIDE.encode() in data:
            bad.append(str(path.relative_to(ROOT)))
    assert not bad, f"files that mention {OUTSIDE!r}: {bad}"
