# Set-up and the two top-level jobs. Both create or refresh .venv and install what they need.
# PyBullet (the bullet extra, the Swarm task) has a wheel for CPython 3.11; elsewhere pip builds it
# from source (about 16 minutes on 2 cores), so prefer python3.11 where it is installed.
PYTHON ?= $(shell command -v python3.11 2>/dev/null || echo python3)
VENV ?= .venv
BIN := $(VENV)/bin

.PHONY: run test lint bench docs-figures clean study-web study-screenshots report-screenshots system-deps

$(BIN)/activate:
	$(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip

# Main job: reproduce the paper's figures and claims into ./report
run: $(BIN)/activate
	$(BIN)/python -m pip install --quiet -e ".[gym,bullet]"
	$(BIN)/choiceset reproduce --out report

# Debian's chromium and npm for the study kit's browser tests (apt-get when allowed, else one
# line naming the packages and the command)
system-deps:
	bash tools/system-deps.sh

# Whole test suite (installs chromium and npm, then the test, ray, gym, bullet, study, ros and hdf5 extras)
test: system-deps $(BIN)/activate
	$(BIN)/python -m pip install --quiet -e ".[test,ray,gym,bullet,study,ros,hdf5]"
	$(BIN)/choiceset study build-web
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
	$(BIN)/python -m pip install --quiet -e ".[gym,bullet]"
	rm -rf build/docs-report
	$(BIN)/choiceset reproduce --out build/docs-report
	mkdir -p docs/figures
	for f in build/docs-report/figures/*.png build/docs-report/figures/*.svg; do \
	  b=$$(basename $$f); case $$b in study.*) b=study-quick.$${b##*.};; worlds.*) continue;; esac; \
	  cp $$f docs/figures/$$b; done

clean:
	rm -rf $(VENV) report .pytest_cache

# The study kit's browser files: jsPsych from npm (npm ci), copied into the served vendor folder
study-web: $(BIN)/activate
	$(BIN)/python -m pip install --quiet -e ".[study]"
	$(BIN)/choiceset study build-web

# Screenshots of every study page (docs/figures/study) from the end-to-end browser test
study-screenshots: study-web
	$(BIN)/python -m pip install --quiet -e ".[test,study]"
	CHOICESET_STUDY_SCREENSHOTS=docs/figures/study $(BIN)/python -m pytest -q tests/test_study_browser.py tests/test_study_arm_browser.py

# Screenshots of the report's first two screens (docs/figures) from its browser test
report-screenshots: system-deps $(BIN)/activate
	$(BIN)/python -m pip install --quiet -e ".[test]"
	CHOICESET_REPORT_SCREENSHOTS=docs/figures $(BIN)/python -m pytest -q tests/test_report_browser.py
