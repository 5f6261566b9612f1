"""README.md stays a short front page whose every ```python block runs as written."""

from __future__ import annotations

import re
from pathlib import Path

import pytest

README = Path(__file__).resolve().parents[1] / "README.md"
MAX_LINES = 300


def python_blocks(text: str, keep_lines: bool = False) -> list[str]:
    """The bodies of the ```python fenced blocks of ``text``, in order; with ``keep_lines`` each is
    preceded by blank lines, so a traceback's line numbers are the README's."""
    blocks = []
    for m in re.finditer(r"^```python\n(.*?)^```[ \t]*$", text, flags=re.M | re.S):
        pad = "\n" * text.count("\n", 0, m.start(1)) if keep_lines else ""
        blocks.append(pad + m.group(1))
    return blocks


def _params():
    params = []
    for i, code in enumerate(python_blocks(README.read_text(encoding="utf-8"), keep_lines=True)):
        line = len(code) - len(code.lstrip("\n")) + 1
        params.append(pytest.param(code, id=f"block{i}-line{line}"))
    return params


def test_readme_is_at_most_300_lines():
    lines = README.read_text(encoding="utf-8").count("\n")
    assert lines <= MAX_LINES, f"README.md has {lines} lines: move the detail to docs/ (at most {MAX_LINES})"


def test_readme_has_python_blocks():
    assert python_blocks(README.read_text(encoding="utf-8")), "README.md shows no ```python example"


def test_the_block_parser_finds_fenced_python_only():
    text = "intro\n```python\nx = 1\n```\n```bash\nls\n```\n```python\ny = 2\n```\n"
    assert python_blocks(text) == ["x = 1\n", "y = 2\n"]


@pytest.mark.parametrize("code", _params())
def test_readme_python_block_runs(code, tmp_path, monkeypatch):
    """Each block runs in a fresh namespace, in an empty working directory (it may write files there)."""
    monkeypatch.chdir(tmp_path)
    exec(compile(code, str(README), "exec"), {"__name__": "__readme__"})
