# The two commands of the README: `make demo` and `make test`.
# Both create .venv on first use and install what they need into it.

PYTHON ?= python3
VENV   := .venv
BIN    := $(VENV)/bin
STAMP  := $(VENV)/.installed-stamp
TYPETREE := build/typecheck/markovgps

.PHONY: demo test lint typecheck pytest bench clean venv

venv: $(STAMP)

$(STAMP): pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip
	$(BIN)/python -m pip install --quiet -e '.[test,plots]'
	touch $@

# mypy cannot see through setuptools' editable import hook, so it checks the
# package through a tree of links that has the installed layout.
$(TYPETREE):
	mkdir -p $(TYPETREE)
	ln -sfn ../../../core $(TYPETREE)/core
	ln -sfn ../../../drivers $(TYPETREE)/drivers
	ln -sfn ../../../daemon $(TYPETREE)/daemon

demo: $(STAMP)
	$(BIN)/markovgps simulate --seeds 20

lint: $(STAMP)
	$(BIN)/ruff check core drivers daemon tests bench
	$(BIN)/ruff format --check core drivers daemon tests bench

typecheck: $(STAMP) $(TYPETREE)
	$(BIN)/mypy -p markovgps

pytest: $(STAMP)
	$(BIN)/python -m pytest -q

test: lint typecheck pytest

bench: $(STAMP)
	$(BIN)/python bench/filter_step.py

clean:
	rm -rf $(VENV) build .mypy_cache .pytest_cache .ruff_cache
