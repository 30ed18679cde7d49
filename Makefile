# raypath: `make demo` runs the main job on the embedded default, `make test` the tests.
# Both create the virtualenv in .venv/ when it is missing (or older than pyproject.toml).

PYTHON ?= python3
VENV := .venv
BIN := $(VENV)/bin
LLVM19 := /usr/lib/x86_64-linux-gnu/libLLVM.so.19.1
export DRJIT_LIBLLVM_PATH ?= $(LLVM19)

.PHONY: demo test test-slow validate validate-quick docs clean-venv

$(BIN)/.installed: pyproject.toml
	test -x $(BIN)/python || $(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip
	$(BIN)/python -m pip install --quiet -e '.[api,dev,validation,distributed,docs]'
	@if [ ! -e $(LLVM19) ] || ! command -v chromedriver >/dev/null; then \
	  if [ "$$(id -u)" = 0 ] && command -v apt-get >/dev/null; then \
	    (apt-get update -qq && apt-get install -y -qq libllvm19 chromium chromium-driver) >/dev/null \
	      || echo "warning: could not install libllvm19/chromium (Sionna and browser tests need them)"; \
	  else echo "warning: apt-get install libllvm19 chromium chromium-driver (Sionna and browser tests need them)"; fi; \
	fi
	touch $@

demo: $(BIN)/.installed
	$(BIN)/raypath info street_canyon
	$(BIN)/raypath coverage street_canyon --tx=-60,0,8 --frequency 3.5e9 --height 1.5 \
	  --cell 2 --max-reflections 3 --cell-average area --sub-samples 4 --out demo-out
	@echo "coverage map: demo-out/coverage.png"

test: $(BIN)/.installed
	$(BIN)/python -m pytest -q

test-slow: $(BIN)/.installed
	$(BIN)/python -m pytest -q -m slow

validate: $(BIN)/.installed
	$(BIN)/python validation/report.py

validate-quick: $(BIN)/.installed
	$(BIN)/python validation/report.py --quick --out build/validation-quick

docs: $(BIN)/.installed
	NO_MKDOCS_2_WARNING=1 $(BIN)/mkdocs build --strict --site-dir build/site
	@echo "reference: build/site/index.html"

clean-venv:
	rm -rf $(VENV)
