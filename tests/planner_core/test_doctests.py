"""The examples in planner_core's docstrings run and print what they show."""

from __future__ import annotations

import doctest
import importlib
import pkgutil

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
