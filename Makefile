# The two quickstart commands: `make demo` (the main job on the shipped model) and
# `make test` (the whole suite).  Both bootstrap .venv first; that is a no-op when
# nothing changed.
SHELL := /bin/bash
ENV := source scripts/env.sh
PYTEST_ARGS ?=
# The suite runs on one pytest-xdist worker per core (at most 4): its ROS tests spend
# much of their time waiting on processes and discovery.  TEST_WORKERS=0 runs it in
# one process.
TEST_WORKERS ?= auto --maxprocesses 4 --dist worksteal

.PHONY: setup demo test lint clean

setup:
	@bash tools/bootstrap.sh

# run_episode.sh exits 1 when the episode ran but not every robot reached its goal in
# the time limit: the demo did its job and printed the outcome, so that is no error.
demo: setup
	@$(ENV) && bash scripts/run_episode.sh --preset 20x20_10 --seed 0; rc=$$?; \
	  if [ $$rc -eq 1 ]; then echo "demo: episode finished, not every robot reached its goal"; \
	  exit 0; fi; exit $$rc

test: setup
	@$(ENV) && python -m pytest test -n $(TEST_WORKERS) $(PYTEST_ARGS)

lint: setup
	@$(ENV) && python -m pytest test/test_lint.py

clean:
	rm -rf build log .venv
