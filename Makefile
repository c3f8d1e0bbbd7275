# Two commands on a fresh machine: `make demo` runs the main job, `make test` runs the tests.
# Each creates .venv and (re)installs the project only when pyproject.toml or constraints.txt has
# changed. constraints.txt pins every package at the version the committed results were made
# with (a solver's new release breaks ties differently: highspy 1.16.1 changed two ILP plans).
PYTHON ?= python3
VENV := .venv
BIN := $(VENV)/bin

.PHONY: demo test lint clean chromium

$(BIN)/python:
	$(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip

$(VENV)/.installed: pyproject.toml constraints.txt | $(BIN)/python
	$(BIN)/python -m pip install --quiet -c constraints.txt -e .
	touch $@

$(VENV)/.installed-test: pyproject.toml constraints.txt | $(BIN)/python
	$(BIN)/python -m pip install --quiet -c constraints.txt -e '.[test]'
	touch $@ $(VENV)/.installed

demo: $(VENV)/.installed
	$(BIN)/replan demo

test: $(VENV)/.installed-test chromium
	$(BIN)/python -m pytest -q

# The browser test of `replan view` renders the page in headless Chromium: install Debian's
# when it is missing and we may (root, apt-get); otherwise say so (the test then skips, or
# fails under CI).
chromium:
	@if ! command -v chromium >/dev/null 2>&1; then \
		if [ "$$(id -u)" = 0 ] && command -v apt-get >/dev/null 2>&1; then \
			apt-get update && apt-get install -y --no-install-recommends chromium; \
		else \
			echo "chromium is not on PATH and cannot be installed here (not root, or no apt-get):" \
				"the browser test will be skipped (sudo apt-get install chromium)"; \
		fi; \
	fi

lint: $(VENV)/.installed-test
	$(BIN)/ruff check replan planners experiments tests

clean:
	rm -rf $(VENV)
