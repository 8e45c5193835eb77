# Two commands: `make demo` and `make test`. Both create .venv and install the project when needed.
PYTHON ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed
DEMO_OUT ?= demo-out

.PHONY: demo test lint clean

$(STAMP): pyproject.toml
	test -x $(BIN)/python || $(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip
	$(BIN)/python -m pip install --quiet -e '.[dev]'
	touch $(STAMP)

demo: $(STAMP)
	$(BIN)/echidna-sim run models/run/demo.toml --out $(DEMO_OUT)

test: $(STAMP)  # both cores: one pytest worker each, a module's tests on one worker
	$(BIN)/python -m pytest -q -n 2 --dist loadscope

lint: $(STAMP)
	$(BIN)/ruff check allocator echidna_sim scripts tests
	$(BIN)/ruff format --check allocator echidna_sim scripts tests

clean:
	rm -rf $(VENV) $(DEMO_OUT) .pytest_cache
