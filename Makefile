# The two quickstart commands: `make demo` (the main job on the shipped model) and
# `make test` (the whole suite).  Both bootstrap .venv first; that is a no-op when
# nothing changed.
SHELL := /bin/bash
ENV := source scripts/env.sh
PYTEST_ARGS ?=

.PHONY: setup demo test lint clean

setup:
	@bash tools/bootstrap.sh

demo: setup
	@$(ENV) && bash scripts/run_episode.sh --preset 20x20_10 --seed 0

test: setup
	@$(ENV) && python -m pytest test $(PYTEST_ARGS)

lint: setup
	@$(ENV) && python -m pytest test/test_lint.py

clean:
	rm -rf build log .venv
