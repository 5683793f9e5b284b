# The two commands a newcomer needs: `make run` and `make test`. Both create .venv on first use:
# `make run` installs what the service runs (53 s from local wheels here), `make test` adds the
# test tools, MuJoCo and coacd (15 s more), so the first answer does not wait for them.
PYTHON ?= python3
VENV   := .venv
BIN    := $(VENV)/bin
STAMP  := $(VENV)/.installed
TEST_STAMP := $(VENV)/.installed-test

.PHONY: install run test test-fast store clean-store bench

$(STAMP): pyproject.toml
	@bash .ci/system-deps
	@test -x $(BIN)/python || $(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install -q --upgrade pip
	$(BIN)/python -m pip install -q -e .
	@touch $(STAMP)

$(TEST_STAMP): $(STAMP)
	$(BIN)/python -m pip install -q -e '.[test]'
	@touch $(TEST_STAMP)

install: $(TEST_STAMP)

run: $(STAMP)
	$(BIN)/graspdb serve

test: $(TEST_STAMP)
	$(BIN)/ruff check .
	$(BIN)/lint-imports
	$(BIN)/python -m pytest -n auto --dist worksteal

test-fast: $(TEST_STAMP)
	$(BIN)/python -m pytest -m "not slow and not integration"

store: $(STAMP)
	$(BIN)/graspdb store build --profile small

bench: $(TEST_STAMP)
	$(BIN)/python bench/templates.py
