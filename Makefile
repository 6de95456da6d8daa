# Two commands for a newcomer: `make demo` (the main job) and `make test` (the test suite).
# Both create .venv themselves with the pinned versions in constraints.txt.
PYTHON ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed-$(shell cat pyproject.toml constraints.txt | cksum | cut -d' ' -f1)
export XLA_FLAGS ?= --xla_cpu_multi_thread_eigen=false intra_op_parallelism_threads=1

.PHONY: install demo test lint clean

install: $(STAMP)

$(STAMP): pyproject.toml constraints.txt
	test -x $(BIN)/python || $(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install -q --upgrade pip
	$(BIN)/python -m pip install -q -c constraints.txt -e ".[test]"
	rm -f $(VENV)/.installed-*
	touch $@

# The main job: the quick preset of the paper's comparison (about 10 minutes on 2 cores; a second
# `make demo` skips the finished runs), then its report (runs/quick/report/report.html).
demo: $(STAMP)
	$(BIN)/ermrl sweep --preset quick --out runs/quick
	$(BIN)/ermrl report runs/quick --out runs/quick/report

test: $(STAMP)
	$(BIN)/python -m pytest -n 2 -q

lint: $(STAMP)
	$(BIN)/python -m pip install -q ruff
	$(BIN)/ruff check src tests benchmarks

clean:
	rm -rf $(VENV) runs
