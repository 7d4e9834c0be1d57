"""The README's Python example runs as written and prints what its ``# ->`` comments say.

Tiger at 4096 sims (where its first action is to listen) compiles a planner and a batch of
its own, so the test is in the slow set (CI runs it).
"""
import contextlib
import io
import os
import re

import pytest

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def readme_example() -> str:
    text = open(os.path.join(REPO, "README.md"), encoding="utf-8").read()
    blocks = re.findall(r"```python\n(.*?)```", text, re.S)
    assert blocks, "no python block in the README"
    return blocks[0]


def expected_lines(code: str) -> list:
    """The ``# -> ...`` comment after each print, without its trailing remark."""
    out = []
    for line in code.splitlines():
        m = re.match(r"\s*(?:.*?#\s*->\s*)(.*)$", line)
        if m and "# ->" in line:
            out.append(re.sub(r"\s*\(.*?\)\s*$", "", m.group(1)).rstrip("."))
    return out


@pytest.mark.slow
def test_readme_python_example_prints_what_it_says():
    code = readme_example()
    want = expected_lines(code)
    assert len(want) == 4, want
    buf = io.StringIO()
    with contextlib.redirect_stdout(buf):
        exec(compile(code, "README.md", "exec"), {})
    got = buf.getvalue().splitlines()
    assert len(got) == len(want), got
    for g, w in zip(got, want):
        # the same words, and the numbers up to the comment's own precision
        assert _words(g) == _words(w) and _numbers(g, w), (g, w)


def _words(text: str) -> str:
    return re.sub(r"\s+", "", re.sub(r"-?\d+\.?\d*", "#", text))


def _numbers(got: str, want: str) -> bool:
    """Every number the comment shows matches the printed one to its decimals."""
    g = re.findall(r"-?\d+\.?\d*", got)
    w = re.findall(r"-?\d+\.?\d*", want)
    if len(g) < len(w):
        return False
    for a, b in zip(g, w):
        decimals = len(b.split(".")[1]) if "." in b else 0
        if round(float(a), decimals) != float(b) and not a.startswith(b):
            return False
    return True
