# The two commands of the README: `make demo` and `make test`.
# Both create .venv on first use and install what they need into it.

PYTHON ?= python3
VENV   := .venv
BIN    := $(VENV)/bin
STAMP  := $(VENV)/.installed-stamp
TYPETREE := build/typecheck/markovgps

.PHONY: demo simulate test lint typecheck pytest bench clean venv

venv: $(STAMP)

$(STAMP): pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip
	$(BIN)/python -m pip install --quiet -e '.[test,plots]'
	@# asyncio-gpsd-client pins pydantic < 2, gpsd-client-async needs 2: the tests run the
	@# former's models through pydantic 2's own v1 API, so it goes in without its pins
	$(BIN)/python -m pip install --quiet --no-deps 'asyncio-gpsd-client==0.2.2'
	touch $@

# mypy cannot see through setuptools' editable import hook, so it checks the
# package through a tree of links that has the installed layout.
$(TYPETREE):
	mkdir -p $(TYPETREE)
	ln -sfn ../../../core $(TYPETREE)/core
	ln -sfn ../../../drivers $(TYPETREE)/drivers
	ln -sfn ../../../daemon $(TYPETREE)/daemon

# The daemon on the simulated receiver of config/demo.toml, and the watch client beside it,
# until Ctrl-C. Each line: time, smoothed lat/lon/height, the filter's 1-sigma, the distance
# from the raw fix, and (the receiver being simulated) the true error of raw and smoothed.
demo: $(STAMP)
	@echo "markovgps demo: daemon on a simulated receiver (5x real time), Ctrl-C to stop"
	@$(BIN)/markovgps run --config config/demo.toml & pid=$$!; \
	trap 'kill $$pid 2>/dev/null; wait $$pid 2>/dev/null' EXIT INT TERM; \
	$(BIN)/markovgps watch 127.0.0.1:2948

# The filter comparison on simulated sessions (the paper's Table 3, with exact expectations).
simulate: $(STAMP)
	$(BIN)/markovgps simulate --seeds 50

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
