"""Prometheus metrics in the text exposition format (0.0.4), written by hand."""

from __future__ import annotations

import bisect
import threading
from collections.abc import Iterable

__all__ = ["Metrics"]

_LATENCY_BUCKETS = (0.001, 0.0025, 0.005, 0.01, 0.025, 0.05, 0.1, 0.25, 0.5, 1.0, 2.5, 5.0, 10.0)
_METHODS = frozenset({"GET", "HEAD", "POST", "PUT", "PATCH", "DELETE", "OPTIONS"})
_CONVERGE_BUCKETS = (0.0001, 0.001, 0.005, 0.01, 0.05, 0.1, 0.5, 1.0, 5.0, 10.0, 30.0)


def _labels(pairs: Iterable[tuple[str, str]]) -> str:
    inner = ",".join(
        f'{k}="{v.replace(chr(92), chr(92) * 2).replace(chr(34), chr(92) + chr(34))}"'
        for k, v in pairs
    )
    return "{" + inner + "}" if inner else ""


class _Histogram:
    def __init__(self, buckets: tuple[float, ...]) -> None:
        self.buckets = buckets
        self.counts = [0] * (len(buckets) + 1)
        self.total = 0.0

    def observe(self, value: float) -> None:
        self.counts[bisect.bisect_left(self.buckets, value)] += 1
        self.total += value

    def lines(self, name: str, labels: tuple[tuple[str, str], ...]) -> list[str]:
        out, acc = [], 0
        for bound, n in zip((*self.buckets, float("inf")), self.counts, strict=True):
            acc += n
            le = "+Inf" if bound == float("inf") else repr(bound)
            out.append(f"{name}_bucket{_labels((*labels, ('le', le)))} {acc}")
        out.append(f"{name}_sum{_labels(labels)} {self.total!r}")
        out.append(f"{name}_count{_labels(labels)} {acc}")
        return out


class Metrics:
    """Counters and histograms of one process; safe to update from worker threads."""

    def __init__(self) -> None:
        self._lock = threading.Lock()
        self._requests: dict[tuple[str, str, str], int] = {}
        self._latency: dict[tuple[str, str], _Histogram] = {}
        self._iterations = 0
        self._converge = _Histogram(_CONVERGE_BUCKETS)
        self._sessions_created = 0
        self._sessions_expired = 0

    def request(self, method: str, route: str, status: int, seconds: float) -> None:
        # A client picks the method, before any key is checked: an audit's 5000 made-up
        # methods grew /metrics to 85,069 lines. Any other than HTTP's own is "other".
        method = method if method in _METHODS else "other"
        with self._lock:
            key = (method, route, str(status))
            self._requests[key] = self._requests.get(key, 0) + 1
            hist = self._latency.setdefault((method, route), _Histogram(_LATENCY_BUCKETS))
            hist.observe(seconds)

    def iterations(self, n: int) -> None:
        with self._lock:
            self._iterations += n

    def convergence(self, seconds: float, iterations: int) -> None:
        with self._lock:
            self._converge.observe(seconds)
            self._iterations += iterations

    def session_created(self) -> None:
        with self._lock:
            self._sessions_created += 1

    def sessions_expired(self, n: int) -> None:
        with self._lock:
            self._sessions_expired += n

    def render(self, *, sessions: int) -> str:
        with self._lock:
            lines = [
                "# HELP planner_http_requests_total HTTP requests by method, route and status.",
                "# TYPE planner_http_requests_total counter",
            ]
            for (method, route, status), n in sorted(self._requests.items()):
                labels = _labels((("method", method), ("route", route), ("status", status)))
                lines.append(f"planner_http_requests_total{labels} {n}")
            lines += [
                "# HELP planner_http_request_duration_seconds HTTP request latency.",
                "# TYPE planner_http_request_duration_seconds histogram",
            ]
            for (method, route), hist in sorted(self._latency.items()):
                lines += hist.lines(
                    "planner_http_request_duration_seconds", (("method", method), ("route", route))
                )
            lines += [
                "# HELP planner_sessions Sessions currently held (-1: the store is unreachable).",
                "# TYPE planner_sessions gauge",
                f"planner_sessions {sessions}",
                "# HELP planner_sessions_created_total Sessions created.",
                "# TYPE planner_sessions_created_total counter",
                f"planner_sessions_created_total {self._sessions_created}",
                "# HELP planner_sessions_expired_total Idle sessions freed by the TTL.",
                "# TYPE planner_sessions_expired_total counter",
                f"planner_sessions_expired_total {self._sessions_expired}",
                "# HELP planner_iterations_total Model iterations run.",
                "# TYPE planner_iterations_total counter",
                f"planner_iterations_total {self._iterations}",
                "# HELP planner_convergence_seconds Time spent converging a landscape per request.",
                "# TYPE planner_convergence_seconds histogram",
                *self._converge.lines("planner_convergence_seconds", ()),
            ]
        return "\n".join(lines) + "\n"
