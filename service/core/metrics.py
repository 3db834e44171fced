"""Prometheus text exposition without a client library.

The service needs a handful of series, so a small registry is simpler than a dependency:
counters and histograms are kept here (thread-safe, the dispatcher thread updates them) and
gauges are read from callbacks when ``/metrics`` is scraped, so that they always match the
database. Values reset when the process restarts, as Prometheus counters may.
"""

from __future__ import annotations

import bisect
import math
import threading
from collections.abc import Callable, Iterable

__all__ = ["Counter", "Gauge", "Histogram", "Registry", "ServiceMetrics"]

LabelKey = tuple[tuple[str, str], ...]


def _labels(key: LabelKey, extra: tuple[tuple[str, str], ...] = ()) -> str:
    pairs = key + extra
    if not pairs:
        return ""
    escaped = (
        f'{k}="{str(v).replace(chr(92), chr(92) * 2).replace(chr(34), chr(92) + chr(34))}"'
        for k, v in pairs
    )
    return "{" + ",".join(escaped) + "}"


def _number(value: float) -> str:
    if math.isinf(value):
        return "+Inf" if value > 0 else "-Inf"
    if float(value).is_integer():
        return str(int(value))
    return repr(float(value))


class _Metric:
    kind = ""

    def __init__(self, name: str, help_text: str):
        self.name = name
        self.help = help_text
        self._lock = threading.Lock()

    def header(self) -> list[str]:
        return [f"# HELP {self.name} {self.help}", f"# TYPE {self.name} {self.kind}"]

    def samples(self) -> list[str]:
        raise NotImplementedError


class Counter(_Metric):
    """A monotonically increasing value per label set."""

    kind = "counter"

    def __init__(self, name: str, help_text: str):
        super().__init__(name, help_text)
        self._values: dict[LabelKey, float] = {}

    def inc(self, amount: float = 1.0, **labels: str) -> None:
        key = tuple(sorted(labels.items()))
        with self._lock:
            self._values[key] = self._values.get(key, 0.0) + amount

    def samples(self) -> list[str]:
        with self._lock:
            items = sorted(self._values.items())
        if not items:
            items = [((), 0.0)]
        return [f"{self.name}{_labels(k)} {_number(v)}" for k, v in items]


class Gauge(_Metric):
    """A value read at scrape time.

    ``read()`` returns a number, or ``{((label, value), ...): number}`` for labelled series.
    """

    kind = "gauge"

    def __init__(self, name: str, help_text: str, read: Callable[[], float | dict]):
        super().__init__(name, help_text)
        self._read = read

    def samples(self) -> list[str]:
        value = self._read()
        if not isinstance(value, dict):
            return [f"{self.name} {_number(value)}"]
        return [f"{self.name}{_labels(key)} {_number(v)}" for key, v in sorted(value.items())]


class Histogram(_Metric):
    """Cumulative buckets, sum and count per label set."""

    kind = "histogram"

    def __init__(self, name: str, help_text: str, buckets: Iterable[float]):
        super().__init__(name, help_text)
        self.buckets = sorted(float(b) for b in buckets)
        # Per label set: [count per finite bucket (not cumulative), sum, total count].
        self._series: dict[LabelKey, tuple[list[int], list[float]]] = {}

    def observe(self, value: float, **labels: str) -> None:
        key = tuple(sorted(labels.items()))
        with self._lock:
            counts, totals = self._series.setdefault(key, ([0] * len(self.buckets), [0.0, 0]))
            index = bisect.bisect_left(self.buckets, value)
            if index < len(self.buckets):
                counts[index] += 1
            totals[0] += value
            totals[1] += 1

    def samples(self) -> list[str]:
        with self._lock:
            items = sorted((k, list(c), list(t)) for k, (c, t) in self._series.items())
        lines = []
        for key, counts, (total, count) in items:
            running = 0
            for bound, n in zip(self.buckets, counts, strict=True):
                running += n
                lines.append(f"{self.name}_bucket{_labels(key, (('le', _number(bound)),))} {running}")
            lines.append(f"{self.name}_bucket{_labels(key, (('le', '+Inf'),))} {int(count)}")
            lines.append(f"{self.name}_sum{_labels(key)} {_number(total)}")
            lines.append(f"{self.name}_count{_labels(key)} {int(count)}")
        return lines


class Registry:
    """The metrics of one application, rendered in registration order."""

    def __init__(self):
        self._metrics: list[_Metric] = []

    def register(self, metric: _Metric) -> _Metric:
        self._metrics.append(metric)
        return metric

    def render(self) -> str:
        lines: list[str] = []
        for metric in self._metrics:
            lines.extend(metric.header())
            lines.extend(metric.samples())
        return "\n".join(lines) + "\n"


#: Solve-time buckets in seconds: small parts take well under a second, large ones minutes.
SOLVE_BUCKETS = (0.1, 0.25, 0.5, 1, 2.5, 5, 10, 30, 60, 120, 300, 600, 1800, 3600)


class ServiceMetrics:
    """The service's own series; gauges that read the database are added by the app."""

    def __init__(self):
        self.registry = Registry()
        r = self.registry
        self.uploads = r.register(Counter("fixture_uploads_total", "STL uploads accepted"))
        self.upload_bytes = r.register(
            Counter("fixture_upload_bytes_total", "Bytes of accepted STL uploads")
        )
        self.jobs_submitted = r.register(Counter("fixture_jobs_submitted_total", "Jobs created"))
        self.solve_seconds = r.register(Histogram(
            "fixture_solve_seconds", "Wall-clock time of job attempts by outcome", SOLVE_BUCKETS
        ))
        self.worker_crashes = r.register(
            Counter("fixture_worker_crashes_total", "Worker processes that died mid-job")
        )

    def add_gauge(self, name: str, help_text: str, read) -> None:
        self.registry.register(Gauge(name, help_text, read))

    def render(self) -> str:
        return self.registry.render()
