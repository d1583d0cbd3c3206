"""Product text (code, docstrings, plot labels, shipped scripts) speaks for itself: it never
points at a tracker's issue numbers."""

from __future__ import annotations

import re
from pathlib import Path

import coopmanip

PKG = Path(coopmanip.__file__).parent


def test_no_issue_references_in_the_package():
    pattern = re.compile(r"\bissues?\s*#?\d+|\bthe issue\b|\bissue's\b", re.IGNORECASE)
    offenders = []
    for path in sorted(PKG.rglob("*")):
        if path.suffix not in (".py", ".yaml", ".xml") or "__pycache__" in path.parts:
            continue
        for lineno, line in enumerate(path.read_text(encoding="utf-8").splitlines(), 1):
            if pattern.search(line):
                offenders.append(f"{path.relative_to(PKG)}:{lineno}: {line.strip()}")
    assert not offenders, "\n".join(offenders)
