"""Executors: where the service's solves run (see :mod:`service.executors.base`)."""

from __future__ import annotations

from .base import Executor

__all__ = ["Executor", "make_executor"]


def make_executor(settings, queue, store, metrics) -> Executor:
    """The executor the ``executor`` setting names: ``local`` or a Dask scheduler address."""
    if settings.executor == "local":
        from .local import LocalExecutor

        return LocalExecutor(settings, queue, store, metrics)
    from .dask_executor import DaskExecutor  # imports distributed only when configured

    return DaskExecutor(settings, queue, store, metrics)
