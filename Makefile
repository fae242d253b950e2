# Quick start (README): `make demo` runs the main job, `make test` runs the tests.
# Both set up .venv/ and the colcon build from nothing when needed (tools/setup.sh).

PY      := .venv/bin/python
PENDUBOT := .venv/bin/pendubot
PYTEST_ARGS ?=

.PHONY: setup demo test test-fast lint firmware bench clean

setup:
	@bash tools/setup.sh

demo: setup
	$(PENDUBOT) demo

# the pure tests on two workers, then the process tests one at a time (tools/test.sh)
test: setup
	@bash tools/test.sh $(PYTEST_ARGS)

# the tests that start no process (no ROS graph, no pty device, no compiler)
test-fast: setup
	$(PY) -m pytest tests -m "not process" -n 2 $(PYTEST_ARGS)

lint: setup
	.venv/bin/ruff check src tests tools firmware

firmware:
	$(MAKE) -C firmware host-test avr

bench: setup
	$(PENDUBOT) bench all

clean:
	rm -rf build .venv runs
