# Two entry points (see README): `make demo` sets up and runs the main job, `make test` sets up
# and runs the default test suite. The venv is rebuilt when pyproject.toml changes.
PY ?= python3.11
VENV := .venv
BIN := $(VENV)/bin

.PHONY: setup demo test test-slow test-viewer test-scale lint clean interop-lerobot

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

# The long tests left out of the default run (the larger experiment files end to end, ...).
test-slow: setup
	$(BIN)/python -m pytest -q -m slow

# The replay drawn by the Rerun web viewer in headless Chromium (apt-get install -y chromium)
test-viewer: setup
	$(BIN)/pip install -q -e '.[shots]'
	$(BIN)/python -m pytest -q -m viewer tests/tools/test_screenshot_replay.py

# Ray and object-storage tests: the ray and s3 extras, a local Ray instance, a local S3 server.
test-scale: setup
	$(BIN)/pip install -q -e '.[dev,ray,s3]'
	$(BIN)/python -m pytest -q -m 'ray or distributed or s3'

lint: setup
	$(BIN)/ruff check vpa tests tools
	$(BIN)/mypy vpa tools

# LeRobot interop: our export loaded by the real lerobot 0.6.1 (Python 3.12) in an environment
# of its own, every frame and action compared with the episodes (tests marked `interop`).
# torch comes first from TORCH_INDEX (the CPU builds); the constraints keep lerobot's
# requirements from replacing it. TORCH_INDEX=https://pypi.org/simple takes PyPI's build
# instead (a CUDA build: several GB).
INTEROP_PY ?= python3.12
INTEROP_VENV ?= .venv-lerobot
TORCH_INDEX ?= https://download.pytorch.org/whl/cpu
INTEROP_CONSTRAINTS := tools/interop/lerobot-constraints.txt

$(INTEROP_VENV)/bin/lerobot-ready: $(INTEROP_CONSTRAINTS)
	test -x $(INTEROP_VENV)/bin/python || $(INTEROP_PY) -m venv $(INTEROP_VENV)
	$(INTEROP_VENV)/bin/pip install -q --index-url $(TORCH_INDEX) -c $(INTEROP_CONSTRAINTS) torch torchvision
	$(INTEROP_VENV)/bin/pip install -q -c $(INTEROP_CONSTRAINTS) 'lerobot[dataset]==0.6.1'
	$(INTEROP_VENV)/bin/python -c 'import lerobot, torch; print("lerobot", lerobot.__version__, "torch", torch.__version__)'
	touch $@

interop-lerobot: setup $(INTEROP_VENV)/bin/lerobot-ready
	VPA_LEROBOT_PYTHON=$(abspath $(INTEROP_VENV))/bin/python $(BIN)/python -m pytest -q -m interop tests/export

clean:
	rm -rf $(VENV) $(INTEROP_VENV) build *.egg-info
