"""Shared configuration of the planner_core tests."""

from __future__ import annotations

import pytest


def pytest_configure(config: pytest.Config) -> None:
    # Hypothesis' failure report touches mypy_extensions.TypedDict, whose DeprecationWarning
    # would turn a falsifying example into an INTERNALERROR under filterwarnings=error.
    config.addinivalue_line(
        "filterwarnings", "ignore:mypy_extensions.TypedDict is deprecated:DeprecationWarning"
    )
