# Resonance: `make run` serves the API, `make test` runs the whole suite.
# The first interpreter on PATH that really runs and is Python 3.11 or newer.
PYTHON ?= $(shell for p in python3 python3.13 python3.12 python3.11; do \
	  $$p -c 'import sys; sys.exit(sys.version_info < (3, 11))' >/dev/null 2>&1 && { command -v $$p; break; }; \
	done)
VENV ?= .venv
PY := $(VENV)/bin/python
HOST ?= 127.0.0.1
PORT ?= 8000
DATABASE_URL ?= sqlite:///./var/resonance.db
LOG_LEVEL ?= INFO
# One worker process per core (at most 4: SQLite takes one writer at a time).
WORKERS ?= $(shell $(PYTHON) -c 'import os; print(min(4, len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count() or 1))' 2>/dev/null || echo 1)
# Per-process metric files of prometheus-client, summed by /metrics; emptied at every start.
METRICS_DIR ?= var/metrics
export DATABASE_URL LOG_LEVEL

.PHONY: install install-dev migrate run lint test test-fast openapi bench bench-quick clean

$(PY):
	@test -n "$(PYTHON)" || { echo "Python 3.11 or newer is needed (python3 on PATH)"; exit 1; }
	$(PYTHON) -m venv $(VENV)

# Serving needs the package alone; the tests, lint and benchmarks add the dev extra.
$(VENV)/.installed: pyproject.toml | $(PY)
	$(PY) -m pip install --quiet --upgrade pip
	$(PY) -m pip install --quiet -e .
	touch $@

$(VENV)/.installed-dev: $(VENV)/.installed
	$(PY) -m pip install --quiet -e '.[dev]'
	touch $@

install: $(VENV)/.installed

install-dev: $(VENV)/.installed-dev

migrate: install
	$(PY) -m alembic upgrade head

run: migrate
	$(PY) -m app.seed examples/steam_turbine.json
	rm -rf $(METRICS_DIR) && mkdir -p $(METRICS_DIR)
	PROMETHEUS_MULTIPROC_DIR=$(abspath $(METRICS_DIR)) $(PY) -m app.serve --host $(HOST) --port $(PORT) --workers $(WORKERS) --log-level $(shell echo $(LOG_LEVEL) | tr A-Z a-z)

# Lint and types first (configuration in pyproject.toml), then the whole suite.
lint: install-dev
	$(PY) -m ruff check app tests bench migrations examples
	$(PY) -m mypy

test: lint
	$(PY) -m pytest

# The edit-test loop: everything but the tests of real processes (servers, browsers, clusters).
test-fast: install-dev
	$(PY) -m pytest -m "not slow" -n 2

# The exported document, then the client's models generated from it (settings in pyproject.toml).
openapi: install-dev
	$(PY) -m app.openapi_export
	$(VENV)/bin/datamodel-codegen

$(VENV)/.installed-bench: $(VENV)/.installed-dev
	$(PY) -m pip install --quiet -e '.[dev,bench]'
	touch $@

bench: $(VENV)/.installed-bench
	$(PY) -m bench

bench-quick: $(VENV)/.installed-bench
	$(PY) -m bench --quick

# The Locust load test (docs/benchmarks.md, "Load test (Locust)"); LOAD_ARGS='--users 5 --seconds 10 --assets 20' for a smoke.
.PHONY: load
$(VENV)/.installed-load: $(VENV)/.installed-dev
	$(PY) -m pip install --quiet -e '.[dev,load]'
	touch $@

load: $(VENV)/.installed-load
	$(PY) -m bench.load.run --workers $(WORKERS) $(LOAD_ARGS)

clean:
	rm -rf $(VENV) var .pytest_cache

# Swagger UI and ReDoc for /docs and /redoc, served from app/static/vendor/ (app/api/docs_pages.py):
# the npm registry's own distributions, with their licences. Set the versions and run it to upgrade.
SWAGGER_UI_VERSION ?= 5.36.0
REDOC_VERSION ?= 2.5.4
.PHONY: vendor-docs
vendor-docs:
	rm -rf var/vendor-docs && mkdir -p var/vendor-docs
	cd var/vendor-docs && npm pack --silent swagger-ui-dist@$(SWAGGER_UI_VERSION) redoc@$(REDOC_VERSION) >/dev/null \
	  && mkdir sw rd && tar xzf swagger-ui-dist-$(SWAGGER_UI_VERSION).tgz -C sw && tar xzf redoc-$(REDOC_VERSION).tgz -C rd
	cd var/vendor-docs/sw/package && cp swagger-ui-bundle.js swagger-ui-bundle.js.LICENSE.txt swagger-ui.css LICENSE NOTICE \
	  $(abspath app/static/vendor/swagger-ui)/
	cd var/vendor-docs/rd/package && cp bundles/redoc.standalone.js bundles/redoc.standalone.js.LICENSE.txt LICENSE \
	  $(abspath app/static/vendor/redoc)/
	sed -i -e 's/^| `swagger-ui-dist` | [^|]* |/| `swagger-ui-dist` | $(SWAGGER_UI_VERSION) |/' \
	  -e 's/^| `redoc` | [^|]* |/| `redoc` | $(REDOC_VERSION) |/' app/static/vendor/README.md
	rm -rf var/vendor-docs
