# eye-orbit: `make demo`, `make test`, `make test-fast`, `make bench`. Each first runs
# scripts/setup.sh, which is idempotent (about 1 s when nothing changed).
SHELL := /bin/bash
VENV  := .venv
PY    := $(VENV)/bin/python
ARGS  ?=

.PHONY: setup demo test test-fast bench soak clean distclean

setup:
	bash scripts/setup.sh

# the node (coarse model, recording) driven by saccade_generator, then the bag's analysis
demo: setup
	$(PY) -m eye_orbit_ros.demo $(ARGS)

# everything (what CI runs, through .ci/run); test tiers and markers: docs/testing.md
test: setup
	$(PY) -m pytest -q test $(ARGS)

# the inner loop: unit and verification tests, no tests marked slow (under 3 minutes on 2 cores)
test-fast: setup
	$(PY) -m pytest -q -m "not slow" test $(ARGS)

bench: setup
	@set -e; shopt -s nullglob; found=0; \
	for b in benchmarks/bench_*.py; do found=1; echo "=== $$b"; $(PY) "$$b" $(ARGS); done; \
	[ $$found = 1 ] || echo "no benchmarks/bench_*.py yet"

# the 10-minute soak of the node on the reduced model (not part of bench)
soak: setup
	$(PY) benchmarks/soak_rom.py $(ARGS)

# Build products only; the venv stays (distclean removes it too).
clean:
	rm -rf build install log *.egg-info .pytest_cache
	find . -path ./.venv -prune -o -name __pycache__ -type d -prune -exec rm -rf {} +

distclean: clean
	rm -rf $(VENV)
