# The two commands: `make run` and `make test` set everything up themselves on a fresh clone.
PYTHON ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed

.PHONY: run test lint bench clean

$(STAMP): pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(BIN)/pip install --quiet --upgrade pip
	$(BIN)/pip install --quiet -e '.[test,dask]'
	touch $(STAMP)

run: $(STAMP)
	$(BIN)/ocbf-traffic run merging --no-progress --out results/make-run

test: $(STAMP)
	$(BIN)/ruff check ocbf_traffic tests
	$(BIN)/pytest -q

bench: $(STAMP)
	$(BIN)/ocbf-traffic bench

lint: $(STAMP)
	$(BIN)/ruff check ocbf_traffic tests

clean:
	rm -rf $(VENV) results/make-run
