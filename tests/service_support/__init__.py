"""Support for the service's end-to-end tests: a real uvicorn process, STL builders, polling.

Imported as ``tests.service_support`` (``python -m pytest`` puts the repository root on
``sys.path``). The pytest fixtures live in :mod:`tests.service_support.fixtures`; each test
module imports the ones it uses.
"""
