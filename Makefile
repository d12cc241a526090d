# Two entry points: `make demo` (the main job) and `make test` (the test suite).
# Both install hwangmod with every extra (render: bpy, train: torch CPU, farm: dask, dev: pytest ...).
PY ?= python3.11
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed

.PHONY: demo test install lint bench clean

$(BIN)/python:
	$(PY) -m venv $(VENV) || python3 -m venv $(VENV)
	$(BIN)/pip install -q --upgrade pip

$(STAMP): pyproject.toml | $(BIN)/python
	$(BIN)/pip install -q -e ".[all]"
	touch $(STAMP)

install: $(STAMP)

demo: $(STAMP)
	$(BIN)/hwangmod render jobs/demo.toml --out out/demo
	$(BIN)/hwangmod validate out/demo
	$(BIN)/hwangmod stats out/demo --plots out/demo/stats

test: $(STAMP)
	@# the browser tests' headless Chromium (Debian packages; as root, only when missing; else those tests skip)
	-@command -v chromium >/dev/null && command -v chromedriver >/dev/null || { [ "$$(id -u)" = 0 ] && \
	  { DEBIAN_FRONTEND=noninteractive apt-get install -y -qq chromium chromium-driver >/dev/null 2>&1 || \
	    { apt-get update -qq >/dev/null 2>&1 && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq chromium chromium-driver >/dev/null 2>&1; }; } || \
	  echo "chromium not installed: the browser tests will skip"; }
	$(BIN)/python -m pytest -q -p no:cacheprovider tests

lint: $(STAMP)
	$(BIN)/ruff check hwangmod tests bench

bench: $(STAMP)
	for b in bench/*.py; do $(BIN)/python $$b || exit 1; done

clean:
	rm -rf out build *.egg-info
