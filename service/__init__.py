"""HTTP and WebSocket service on planner_core: a session is one vehicle, one map, one goal."""

from __future__ import annotations

__all__ = ["__version__"]

__version__ = "1.0.0"
