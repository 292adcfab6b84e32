"""The examples in planner_core's docstrings run and print what they show."""

from __future__ import annotations

import doctest
import importlib
import pkgutil
import re
from pathlib import Path

import pytest

import planner_core

# Not __main__: importing it runs the command line.
MODULES = sorted(
    m.name
    for m in pkgutil.iter_modules(planner_core.__path__, "planner_core.")
    if m.name != "planner_core.__main__"
)


@pytest.mark.parametrize("name", MODULES)
def test_docstring_examples(name: str) -> None:
    result = doctest.testmod(importlib.import_module(name), optionflags=doctest.ELLIPSIS)
    assert result.failed == 0


def test_the_readme_example_runs_and_prints_what_it_says(
    capsys: pytest.CaptureFixture[str],
) -> None:
    # Regression (an audit): the README's first example returned `unreachable`, its margin
    # closing every route of that small map, so it showed no planning at all.
    readme = (Path(__file__).resolve().parents[2] / "README.md").read_text()
    block = re.search(r"```python\n(.*?)```", readme, re.S)
    assert block is not None
    exec(compile(block.group(1), "README.md", "exec"), {})
    lines = capsys.readouterr().out.splitlines()
    assert lines[0] == "arrived 13.41 2.0"
    assert lines[1:] == ["(1, 1) moving", "(1, 2) moving", "(1, 3) moving"]
