# Two entry points: `make demo` (the main job) and `make test` (the test suite).
# Both install hwangmod with every extra (render: bpy, train: torch CPU, farm: dask, dev: pytest ...).
PY ?= python3.11
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed

PIP_VERSION := 26.3.1
LOCK := requirements.lock

.PHONY: demo test install deps lint bench clean

$(BIN)/python:
	@echo "== creating $(VENV) (python venv)"
	$(PY) -m venv $(VENV) || python3 -m venv $(VENV)
	$(BIN)/pip install -q pip==$(PIP_VERSION)

# every package at the version in the lock (pyproject.toml keeps ranges for library users)
$(STAMP): pyproject.toml $(LOCK) | $(BIN)/python
	@echo "== installing hwangmod[all] from $(LOCK) into $(VENV) (about 2 minutes on a fresh machine)"
	$(BIN)/pip install -q -c $(LOCK) -e ".[all]"
	touch $(STAMP)

install: $(STAMP)

demo: $(STAMP)
	$(BIN)/hwangmod render jobs/demo.toml --out out/demo
	$(BIN)/hwangmod validate out/demo
	$(BIN)/hwangmod stats out/demo --plots out/demo/stats

# system packages for the labelling UI's browser test (Debian's chromium + chromium-driver, with apt-get):
# an explicit step that says what it installs; `make test` skips that test, with the reason, without them
deps:
	@if command -v chromium >/dev/null && command -v chromedriver >/dev/null; then \
	  echo "== chromium and chromedriver present"; \
	else \
	  echo "== installing Debian packages chromium chromium-driver (apt-get, about 1 minute)"; \
	  apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq chromium chromium-driver; \
	fi

test: $(STAMP)
	@echo "== running the test suite (pytest; about 10 minutes on 2 cores)"
	$(BIN)/python -m pytest -q -p no:cacheprovider tests

lint: $(STAMP)
	$(BIN)/ruff check hwangmod tests bench

bench: $(STAMP)
	for b in bench/*.py; do $(BIN)/python $$b || exit 1; done

clean:
	rm -rf out build *.egg-info
