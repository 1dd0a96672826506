# nerftwin: two commands. `make demo` runs the main job; `make test` runs the whole suite.
PYTHON ?= python3
VENV ?= .venv
PY := $(VENV)/bin/python
PIP := $(PY) -m pip
# The CPU build of PyTorch; on this team's machines it installs from local disk in seconds.
# For a CUDA build: `make setup TORCH_SPEC="torch"` (or install torch yourself first).
TORCH_SPEC ?= torch==2.13.0
DEMO_OUT ?= demo_out
# Test files run in this many processes (pytest-xdist; one file stays in one process), in the order the tests'
# conftest gives (the longest first; xdist would otherwise start the files with the most tests first).
TEST_WORKERS ?= 2

.PHONY: setup demo test clean

$(VENV)/.installed: pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(PIP) install --quiet --upgrade pip
	@if command -v nvidia-smi >/dev/null 2>&1 && nvidia-smi >/dev/null 2>&1; then \
		echo "CUDA GPU found: installing the default (CUDA) PyTorch build"; \
		$(PIP) install --quiet torch; \
	elif $(PY) -c "import torch" >/dev/null 2>&1; then \
		echo "PyTorch already installed: $$($(PY) -c 'import torch; print(torch.__version__)')"; \
	else \
		echo "No CUDA GPU: installing the CPU build of PyTorch ($(TORCH_SPEC))"; \
		$(PIP) install --quiet "$(TORCH_SPEC)"; \
	fi
	$(PIP) install --quiet -e ".[dev]"
	@$(VENV)/bin/nerftwin setup-weights || echo "LPIPS weights not set up (offline?): eval reports LPIPS as null until 'nerftwin setup-weights' runs"
	@touch $@

setup: $(VENV)/.installed

demo: setup
	$(VENV)/bin/nerftwin demo -o $(DEMO_OUT)

test: setup
	$(PY) -m ruff check src tests benchmarks
	$(PY) -m pytest -q -n $(TEST_WORKERS) --dist loadfile --no-loadscope-reorder

clean:
	rm -rf $(VENV) $(DEMO_OUT) build src/*.egg-info
