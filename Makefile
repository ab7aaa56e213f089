# The README's two set-up commands: `make demo` and `make test`.
# Both create .venv (if missing) and install the project into it from this tree.
PYTHON ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed

.PHONY: demo test lint install clean

$(BIN)/python:
	$(PYTHON) -m venv $(VENV)

$(STAMP): $(BIN)/python pyproject.toml
	$(BIN)/python -m pip install --quiet --upgrade pip
	$(BIN)/python -m pip install --quiet -e ".[dev]"
	touch $(STAMP)

install: $(STAMP)

demo: $(STAMP)
	$(BIN)/surgkb demo

# Schemathesis gives every operation's test the same node id, which pytest-xdist's file
# scheduling would run once: those run in a second, serial pytest.
SCHEMATHESIS := tests/service/test_service_schemathesis.py

test: $(STAMP)
	$(BIN)/ruff check .
	$(BIN)/ruff format --check .
	$(BIN)/python -m pytest -n auto --dist loadfile --ignore=$(SCHEMATHESIS)
	$(BIN)/python -m pytest $(SCHEMATHESIS)

lint: $(STAMP)
	$(BIN)/ruff check --fix .
	$(BIN)/ruff format .

clean:
	rm -rf $(VENV) build *.egg-info
