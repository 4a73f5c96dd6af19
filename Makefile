PYTHON ?= python3
VENV   := .venv
PY     := $(VENV)/bin/python
STAMP_RUN  := $(VENV)/.installed-run
STAMP_TEST := $(VENV)/.installed-test

# the dependency set CI tests (constraints.txt); pip install swarmftc alone is unpinned
PIP := $(PY) -m pip install -q -c constraints.txt

.PHONY: run test bench lint docs clean clean-cache constraints

$(PY):
	$(PYTHON) -m venv $(VENV)
	$(PY) -m pip install -q --upgrade pip

# every extra (runtime, dask, physics): every command the README shows works after make run
$(STAMP_RUN): pyproject.toml constraints.txt | $(PY)
	$(PIP) -e '.[all]'
	touch $@

$(STAMP_TEST): pyproject.toml constraints.txt | $(PY)
	$(PIP) -e '.[dev]'
	touch $@ $(STAMP_RUN)

## run: the paper's scenario (Section 5): summary, time series and Figures 1-3 in out/paper
run: $(STAMP_RUN)
	$(VENV)/bin/swarmftc run scenarios/paper.toml --out out/paper

## test: the whole suite, lint included
test: $(STAMP_TEST)
	$(VENV)/bin/ruff check src tests benchmarks
	$(PY) -m pytest -q --durations=30

## bench: speed and memory targets, printed side by side
bench: $(STAMP_TEST)
	$(PY) benchmarks/bench_sim.py
	$(PY) benchmarks/bench_sweep.py

## docs: the documentation site into site/ (reference pages generated from the code)
docs: $(STAMP_TEST)
	NO_MKDOCS_2_WARNING=1 $(VENV)/bin/mkdocs build --strict

lint: $(STAMP_TEST)
	$(VENV)/bin/ruff check src tests benchmarks

## clean-cache: numba's compiled kernels (its cache does not notice edits to called kernels)
clean-cache:
	find src -name '*.nbi' -delete -o -name '*.nbc' -delete

clean: clean-cache
	rm -rf $(VENV) out .pytest_cache site

## constraints: renew constraints.txt from this .venv (newest versions: `pip install -U`
## what you want first, then run the whole suite before committing it)
constraints: $(STAMP_TEST)
	{ grep '^#' constraints.txt; $(PY) -m pip freeze --exclude-editable \
	  | sed 's/$$/ ; python_version == "3.11"/'; } > constraints.txt.new
	mv constraints.txt.new constraints.txt
