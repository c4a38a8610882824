# Developer shortcuts. Each target uses the active Python environment.
PYTHON ?= python

.PHONY: demo test lint format bench ci

demo:  ## the README's main job
	bash .ci/readme-command main

test:
	$(PYTHON) -m pytest

lint:
	$(PYTHON) -m ruff check .
	$(PYTHON) -m ruff format --check .

format:
	$(PYTHON) -m ruff format .
	$(PYTHON) -m ruff check --fix .

bench:
	for script in benchmarks/bench_*.py; do echo "== $$script"; $(PYTHON) $$script || exit 1; done

ci:
	bash .ci/run
