"""Every Python example in docs/*.md runs as written (``python sketch`` blocks are outlines)."""

from __future__ import annotations

import re
from pathlib import Path

import pytest

DOCS = Path(__file__).resolve().parents[1] / "docs"
BLOCKS = [
    (path.name, i, code)
    for path in sorted(DOCS.glob("*.md"))
    for i, code in enumerate(
        re.findall(r"```python\n(.*?)```", path.read_text(encoding="utf-8"), flags=re.S)
    )
]


def test_docs_have_examples():
    assert len(BLOCKS) >= 4


@pytest.mark.parametrize(("doc", "index", "code"), BLOCKS, ids=[f"{d}[{i}]" for d, i, _ in BLOCKS])
def test_docs_example_runs(doc, index, code, tmp_path, monkeypatch):
    from choiceset.learners import LEARNERS, unregister_learner

    assert "from choiceset._" not in code, "docs must use public names"
    monkeypatch.chdir(tmp_path)
    before = set(LEARNERS)
    try:
        exec(compile(code, f"{doc}[python block {index}]", "exec"), {})
    finally:
        for name in set(LEARNERS) - before:
            unregister_learner(name)
