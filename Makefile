# Two commands for a newcomer: `make demo` (the main job) and `make test` (the test suite).
# Each creates .venv itself with the pinned versions in constraints.txt: the demo installs what it
# needs (ermrl and the report's libraries), the tests add Ray, pytest, TensorBoard and ruff. A
# test install also serves the demo.
PYTHON ?= python3
VENV := .venv
BIN := $(VENV)/bin
HASH := $(shell cat pyproject.toml constraints.txt | cksum | cut -d' ' -f1)
DEMO_STAMP := $(VENV)/.installed-report-$(HASH)
TEST_STAMP := $(VENV)/.installed-test-$(HASH)
PIP_QUIET ?= -q

.PHONY: install install-demo demo test lint docs constraints clean

install: $(TEST_STAMP)
install-demo: $(DEMO_STAMP)

$(VENV)/bin/python:
	$(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install $(PIP_QUIET) --upgrade pip

$(DEMO_STAMP): pyproject.toml constraints.txt | $(VENV)/bin/python
	$(BIN)/python -m pip install $(PIP_QUIET) -c constraints.txt -e ".[report]"
	rm -f $(VENV)/.installed-report-*
	touch $@

$(TEST_STAMP): pyproject.toml constraints.txt | $(VENV)/bin/python
	$(BIN)/python -m pip install $(PIP_QUIET) -c constraints.txt -e ".[test]"
	rm -f $(VENV)/.installed-*
	touch $@ $(DEMO_STAMP)

# The main job: the quick preset of the paper's comparison (a second `make demo` skips the
# finished runs), then its report (runs/quick/report/report.html).
demo: $(DEMO_STAMP)
	$(BIN)/ermrl sweep --preset quick --out runs/quick
	$(BIN)/ermrl report runs/quick --out runs/quick/report

test: $(TEST_STAMP)
	$(BIN)/python -m pytest -n 2 --dist worksteal -q --durations=10

# ruff, mypy over src/ (pyproject.toml's [tool.mypy]), and no Python file over 400 lines (a
# module that long is doing two things).
lint: $(TEST_STAMP)
	$(BIN)/ruff check src tests benchmarks examples tools
	$(BIN)/mypy
	@long=$$(find src tests benchmarks examples tools -name '*.py' -exec awk 'END { if (NR > 400) \
	  print FILENAME ": " NR " lines (the ceiling is 400)" }' {} \;); \
	if [ -n "$$long" ]; then echo "$$long"; exit 1; fi

# The documentation site (mkdocs.yml) into build/site, strict: a broken link, anchor or
# cross-reference fails; offline. NO_MKDOCS_2_WARNING: Material's notice about MkDocs 2.
docs: $(TEST_STAMP)
	NO_MKDOCS_2_WARNING=1 $(BIN)/mkdocs build --strict --quiet

# constraints.txt is `pip freeze` of exactly the environment `make test` builds, made in a fresh
# venv from the current pins (UPGRADE=1: from the newest versions pyproject.toml allows).
constraints:
	rm -rf /tmp/ermrl-constraints && $(PYTHON) -m venv /tmp/ermrl-constraints
	/tmp/ermrl-constraints/bin/python -m pip install -q --upgrade pip
	/tmp/ermrl-constraints/bin/python -m pip install -q $(if $(UPGRADE),,-c constraints.txt) ".[test]"
	{ echo "# pip freeze of the environment 'make test' builds (pip install -c constraints.txt -e '.[test]')."; \
	  echo "# Regenerate with 'make constraints' (UPGRADE=1 for the newest allowed versions)."; \
	  /tmp/ermrl-constraints/bin/python -m pip freeze --exclude ermrl; } > constraints.txt.new
	mv constraints.txt.new constraints.txt

clean:
	rm -rf $(VENV) runs
