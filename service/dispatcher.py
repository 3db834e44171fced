"""Compatibility: the local process pool is now :mod:`service.executors.local`."""

from .executors.local import Dispatcher, LocalExecutor

__all__ = ["Dispatcher", "LocalExecutor"]
