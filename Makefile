# Two entry points (see README): `make demo` sets up and runs the main job, `make test` sets up
# and runs the default test suite. The venv is rebuilt when pyproject.toml changes.
PY ?= python3.11
VENV := .venv
BIN := $(VENV)/bin

.PHONY: setup demo test test-viewer lint clean

$(BIN)/vpa: pyproject.toml
	test -x $(BIN)/python || $(PY) -m venv $(VENV)
	$(BIN)/pip install -q --upgrade pip
	# CPU build of torch from this machine's disk; an unpinned torch pulls a multi-GB CUDA build.
	$(BIN)/pip install -q torch==2.13.0
	$(BIN)/pip install -q -e '.[dev]'
	touch $(BIN)/vpa

setup: $(BIN)/vpa

demo: setup
	$(BIN)/vpa demo

test: setup
	$(BIN)/python -m pytest -q

# The replay drawn by the Rerun web viewer in headless Chromium (apt-get install -y chromium)
test-viewer: setup
	$(BIN)/pip install -q -e '.[shots]'
	$(BIN)/python -m pytest -q -m viewer tests/tools/test_screenshot_replay.py

lint: setup
	$(BIN)/ruff check vpa tests tools
	$(BIN)/mypy vpa tools

clean:
	rm -rf $(VENV) build *.egg-info
