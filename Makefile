# The two commands a user needs: `make demo` and `make test`. Each sets up .venv on first use.
PYTHON ?= python3
VENV ?= .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.installed-stamp

.PHONY: demo test test-slow lint format bench bench-deps setup system-deps clean-demo

setup: $(STAMP)

# Open3D needs libusb-1.0 from the system; install it when we can, else say what to install.
system-deps:
	@bash scripts/system_deps.sh

$(STAMP): pyproject.toml | system-deps
	@test -x $(PY) || $(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet --upgrade pip
	$(PY) -m pip install --quiet -e ".[test]"
	@touch $(STAMP)

demo: $(STAMP)
	@bash scripts/demo.sh

# Two pytest worker processes: XLA compiles on one thread, so one process leaves a core idle
# much of the time (2 cores: 15 min 50 s in one process, 12 min 11 s in two). TEST_WORKERS=0
# runs the suite in this process (for a debugger); more workers need ~3 GB of memory each.
TEST_WORKERS ?= 2

test: $(STAMP)
	$(PY) -m pytest -q -m "not slow" -n $(TEST_WORKERS) tests

test-slow: $(STAMP)
	$(PY) -m pytest -q -m slow tests

lint: $(STAMP)
	$(VENV)/bin/ruff check .
	$(VENV)/bin/ruff format --check .
	$(VENV)/bin/lint-imports --no-logo

format: $(STAMP)
	$(VENV)/bin/ruff format .
	$(VENV)/bin/ruff check --fix .

# jemalloc for the benches (scripts/with_jemalloc.sh says why); optional: without it they
# run with the system malloc and say so.
bench-deps:
	@ldconfig -p 2>/dev/null | grep -q 'libjemalloc.so.2' || { [ "$$(id -u)" = "0" ] && command -v apt-get >/dev/null && (apt-get install -y -qq libjemalloc2 >/dev/null 2>&1 || (apt-get update -qq >/dev/null && apt-get install -y -qq libjemalloc2 >/dev/null)); } || true

WITH_JEMALLOC := bash scripts/with_jemalloc.sh

bench: $(STAMP) bench-deps
	$(WITH_JEMALLOC) $(PY) bench/bench_ops.py
	$(WITH_JEMALLOC) $(PY) bench/bench_model.py
	$(WITH_JEMALLOC) $(PY) bench/bench_baselines.py
	$(WITH_JEMALLOC) $(PY) bench/bench_loop_detector.py

clean-demo:
	rm -rf runs/demo
