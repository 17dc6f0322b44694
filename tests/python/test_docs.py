"""docs/python.md's worked example runs as written: every ```python block, in order, in one
namespace, in a fresh directory."""
import os
import re

import pytest

DOC = os.path.join(os.path.dirname(__file__), "..", "..", "docs", "python.md")


def blocks():
    text = open(DOC).read()
    return re.findall(r"```python\n(.*?)```", text, flags=re.S)


def test_the_worked_example_runs(tmp_path, monkeypatch):
    pytest.importorskip("dustysph._core", reason="the compiled core is built by scripts/setup-python.sh")
    code = blocks()
    assert len(code) >= 7, "the example lost its blocks"
    monkeypatch.chdir(tmp_path)
    namespace = {}
    for i, block in enumerate(code):
        exec(compile(block, f"docs/python.md block {i + 1}", "exec"), namespace)
    for f in ("rz.png", "column.png", "disc.checkpoint", "run/disc_00002", "run/disc_00002.h5"):
        assert (tmp_path / f).exists(), f
