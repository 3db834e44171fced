"""The service's Prometheus metrics, on ``prometheus_client``.

Each app gets its own :class:`~prometheus_client.CollectorRegistry` (tests build several apps
in one process), holding the service's counters and histogram, the process collector
(``process_cpu_seconds_total``, ``process_resident_memory_bytes``, open file descriptors,
...) and the gauges that read the database: those are collected from callbacks when
``/metrics`` is scraped, so that they always match it. The library writes the text format,
escaping label values and HELP text. Values reset when the process restarts, as Prometheus
counters may.
"""

from __future__ import annotations

from collections.abc import Callable

import prometheus_client
from prometheus_client import CollectorRegistry, Counter, Histogram, ProcessCollector
from prometheus_client.core import GaugeMetricFamily
from prometheus_client.registry import Collector

__all__ = ["CallbackGauges", "SOLVE_BUCKETS", "ServiceMetrics"]

#: ``*_created`` series for every counter double what is scraped and say nothing useful here
#: (the process start time is ``process_start_time_seconds``).
prometheus_client.disable_created_metrics()

#: Solve-time buckets in seconds: small parts take well under a second, large ones minutes.
SOLVE_BUCKETS = (0.1, 0.25, 0.5, 1, 2.5, 5, 10, 30, 60, 120, 300, 600, 1800, 3600)

#: What a gauge callback returns: a number, or ``{((label, value), ...): number}``.
GaugeRead = Callable[[], "float | dict"]


class CallbackGauges(Collector):
    """Gauges whose values are read from callbacks at scrape time, in registration order."""

    def __init__(self):
        self._gauges: list[tuple[str, str, GaugeRead]] = []

    def add(self, name: str, help_text: str, read: GaugeRead) -> None:
        self._gauges.append((name, help_text, read))

    def collect(self):
        for name, help_text, read in self._gauges:
            value = read()
            if not isinstance(value, dict):
                family = GaugeMetricFamily(name, help_text, value=float(value))
            else:
                labels = sorted({k for key in value for k, _ in key})
                family = GaugeMetricFamily(name, help_text, labels=labels)
                for key, v in sorted(value.items()):
                    given = dict(key)
                    family.add_metric([str(given.get(k, "")) for k in labels], float(v))
            yield family

    def describe(self):
        # Nothing to check at registration: the names are the service's own.
        return []


class _Outcomes:
    """A histogram labelled by outcome, observed as ``observe(seconds, outcome=...)``."""

    def __init__(self, histogram: Histogram):
        self._histogram = histogram

    def observe(self, value: float, **labels: str) -> None:
        self._histogram.labels(**labels).observe(value)


class ServiceMetrics:
    """The service's own series; gauges that read the database are added by the app."""

    def __init__(self):
        self.registry = r = CollectorRegistry(auto_describe=False)
        self.uploads = Counter("fixture_uploads", "STL uploads accepted", registry=r)
        self.upload_bytes = Counter("fixture_upload_bytes", "Bytes of accepted STL uploads",
                                    registry=r)
        self.jobs_submitted = Counter("fixture_jobs_submitted", "Jobs created", registry=r)
        self.solve_seconds = _Outcomes(Histogram(
            "fixture_solve_seconds", "Wall-clock time of job attempts by outcome",
            ["outcome"], buckets=SOLVE_BUCKETS, registry=r))
        self.worker_crashes = Counter("fixture_worker_crashes",
                                      "Worker processes that died mid-job", registry=r)
        self.webhook_sends = Counter("fixture_webhook_sends",
                                     "Webhook sends by outcome (delivered: a 2xx answer)",
                                     ["outcome"], registry=r)
        self._gauges = CallbackGauges()
        r.register(self._gauges)
        ProcessCollector(registry=r)

    def add_gauge(self, name: str, help_text: str, read: GaugeRead) -> None:
        self._gauges.add(name, help_text, read)

    def render(self) -> str:
        """The text exposition format 0.0.4."""
        return prometheus_client.generate_latest(self.registry).decode("utf-8")
