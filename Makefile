# Set-up and the two top-level jobs. Both create or refresh .venv and install what they need.
PYTHON ?= python3
VENV ?= .venv
BIN := $(VENV)/bin

.PHONY: run test lint bench docs-figures clean

$(BIN)/activate:
	$(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip

# Main job: reproduce the paper's figures and claims into ./report
run: $(BIN)/activate
	$(BIN)/python -m pip install --quiet -e ".[gym]"
	$(BIN)/choiceset reproduce --out report

# Whole test suite (installs the test, ray and gym extras)
test: $(BIN)/activate
	$(BIN)/python -m pip install --quiet -e ".[test,ray,gym]"
	$(BIN)/ruff check src tests benchmarks
	$(BIN)/mypy
	$(BIN)/python -m pytest -q -n 2

lint: $(BIN)/activate
	$(BIN)/ruff check src tests benchmarks
	$(BIN)/ruff format --check src tests benchmarks

bench: $(BIN)/activate
	$(BIN)/python -m pip install --quiet -e ".[test,bench]"
	$(BIN)/python benchmarks/run_all.py --nuts --all

# Regenerate the figures shown in docs/ from a fresh quick reproduction
docs-figures: $(BIN)/activate
	$(BIN)/python -m pip install --quiet -e ".[gym]"
	rm -rf build/docs-report
	$(BIN)/choiceset reproduce --out build/docs-report
	mkdir -p docs/figures
	cp build/docs-report/figures/*.png build/docs-report/figures/*.svg docs/figures/

clean:
	rm -rf $(VENV) report .pytest_cache
