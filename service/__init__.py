"""fixture_service: the HTTP face of :mod:`fixture_core`.

STL uploads go into a content-addressed store, solver jobs into a queue (SQLite, or
PostgreSQL for several replicas), and an executor runs each attempt in a worker process
(see :mod:`service.executors`). The
application is built by :func:`service.main.create_app`; ``python -m service`` serves it.

This package imports nothing heavy at import time on purpose: the worker processes import
:mod:`service.worker`, and they must set their BLAS thread limits before numpy is loaded.
"""

__version__ = "0.1.0"
