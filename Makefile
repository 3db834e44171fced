# Two commands set everything up: `make serve` and `make test` (see README.md).
PYTHON ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed

.PHONY: serve test test-fast system-deps lint openapi constraints bench clean

# The runtime dependencies at the versions the image pins (constraints.txt), so that a fresh
# clone tests what ships: an upstream release (starlette 1.11 changed a method the service
# overrides) cannot change a clone's behaviour between one CI run and the next.
$(STAMP): pyproject.toml constraints.txt
	test -x $(BIN)/python || $(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install -q --upgrade pip
	$(BIN)/python -m pip install -q -e '.[test]' --constraint constraints.txt
	touch $(STAMP)

serve: $(STAMP)
	$(BIN)/python -m service

# The system tests need Debian's chromium (browser tests; never `playwright install`, it
# downloads) and postgresql (scale-out tests). Installed with apt-get where we may (root).
# Under CI=true a failed install fails the run, and so would the tests' skips
# (tests/ci_skips.py); elsewhere a missing package is reported and its tests skip.

system-deps:
	@missing=""; command -v chromium >/dev/null || missing=" chromium"; \
	ls /usr/lib/postgresql/*/bin/initdb >/dev/null 2>&1 || missing="$$missing postgresql"; \
	if [ -z "$$missing" ]; then exit 0; fi; \
	case "$$CI" in true|TRUE|True|1|yes) ci=1 ;; *) ci= ;; esac; \
	if command -v apt-get >/dev/null && [ "$$(id -u)" = 0 ]; then \
		echo "installing$$missing (apt-get)"; \
		if (apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq $$missing); then exit 0; fi; \
	fi; \
	if [ -n "$$ci" ]; then \
		echo "CI=true, and$$missing could not be installed (needs root and apt-get)" >&2; \
		exit 1; \
	fi; \
	echo "not installed:$$missing (needs root and apt-get): their tests will skip"

# Everything, as CI runs it: lint, then the whole suite on 2 pytest-xdist workers. Each test
# file runs on one worker (--dist loadfile): its module-scoped servers start once, and the
# scale-out tests keep their order.
test: $(STAMP) system-deps
	$(BIN)/ruff check fixture_core service tests bench
	$(BIN)/python -m pytest -n 2 --dist loadfile

# The edit loop: core and unit tests only, no service process, browser, database or cluster.
FAST_MARKERS := not server and not browser and not postgres and not dask and not slow

test-fast: $(STAMP)
	$(BIN)/python -m pytest -n 2 -q -m "$(FAST_MARKERS)"

lint: $(STAMP)
	$(BIN)/ruff check fixture_core service tests bench

openapi: $(STAMP)
	$(BIN)/python -m service.openapi_export openapi/openapi.json

# The Dockerfile's lock file: the runtime dependencies as a clean install resolves them today.
constraints:
	rm -rf .venv-lock && $(PYTHON) -m venv .venv-lock
	.venv-lock/bin/python -m pip install -q --upgrade pip && .venv-lock/bin/python -m pip install -q .
	{ echo "# The Dockerfile's lock file: every runtime dependency of a clean 'pip install .' on Python 3.11"; \
	  echo "# (pip freeze). Regenerate with 'make constraints'; tests/test_service_image.py checks it."; \
	  .venv-lock/bin/python -m pip freeze --exclude fixture-service; } > constraints.txt
	rm -rf .venv-lock

bench: $(STAMP)
	$(BIN)/python -m pip install -q -e '.[test,bench]'
	$(BIN)/python bench/bench_core.py
	$(BIN)/python bench/icr_anywhere.py
	$(BIN)/python bench/bench_service.py
	$(BIN)/python bench/bench_poll_cost.py
	$(BIN)/python bench/bench_scale.py

clean:
	rm -rf $(VENV) .pytest_cache build *.egg-info
