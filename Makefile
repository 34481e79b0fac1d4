# hand_rig: every target creates the venvs it needs (scripts/venv.sh; fast when up to date).
#   make demo      run the demo (Blender 5.3) into out/
#   make test      lint, then the test suite on Blender 5.3 and on Blender 4.2
#   make build     extension zips for all platforms into dist/
SHELL := bash
.SHELLFLAGS := -euo pipefail -c
MAKEFLAGS += --no-print-directory

PY53 := .venv/blender-5.3/bin/python
PY42 := .venv/blender-4.2/bin/python
PYTEST_ARGS ?= -q
TESTS ?= tests
LINT_PATHS := hand_rig tests scripts bench

.PHONY: help demo test test-5.3 test-4.2 lint build bench clean distclean venvs venv-5.3 venv-4.2

help:
	@echo "make demo       run the demo on Blender 5.3 (writes out/)"
	@echo "make test       lint + tests on Blender 5.3 and 4.2 (what CI runs)"
	@echo "make test-5.3   tests on Blender 5.3 only (TESTS=tests/core PYTEST_ARGS='-q -k fk')"
	@echo "make test-4.2   tests on Blender 4.2 only"
	@echo "make lint       ruff check $(LINT_PATHS)"
	@echo "make build      extension zips for all platforms into dist/"
	@echo "make bench      bench/run.py on Blender 5.3"
	@echo "make clean      remove build outputs and caches (distclean: also .venv)"

venv-5.3:
	@scripts/venv.sh 5.3

venv-4.2:
	@scripts/venv.sh 4.2

# Both venvs, created in parallel (each line of output says which one it is about).
venvs:
	@scripts/venv.sh 5.3 & p53=$$!; scripts/venv.sh 4.2 & p42=$$!; \
	 s=0; wait $$p53 || s=1; wait $$p42 || s=1; exit $$s

demo: venv-5.3
	$(PY53) -m hand_rig demo --out out

lint: venv-5.3
	@echo "=== ruff check $(LINT_PATHS)"
	@$(PY53) -m ruff check $(LINT_PATHS)

# One pytest run per Blender version; the banner says which bpy and Python run it.
define pytest_on
	@echo "=== pytest on Blender $(1): $$($(2) -c 'import sys, importlib.metadata as m; print(", ".join(f"{p} {m.version(p)}" for p in ("bpy", "numpy", "scipy")) + ", Python " + sys.version.split()[0])')"
	@$(2) -m pytest $(PYTEST_ARGS) $(TESTS)
endef

test-5.3: venv-5.3
	$(call pytest_on,5.3,$(PY53))

test-4.2: venv-4.2
	$(call pytest_on,4.2,$(PY42))

# Runs every step even when one fails, then fails if any did.
test: venvs
	@s=0; \
	 if $(MAKE) lint; then r_lint=passed; else r_lint=FAILED; s=1; fi; \
	 if $(MAKE) test-5.3; then r53=passed; else r53=FAILED; s=1; fi; \
	 if $(MAKE) test-4.2; then r42=passed; else r42=FAILED; s=1; fi; \
	 echo "=== summary: lint $$r_lint | Blender 5.3 $$r53 | Blender 4.2 $$r42"; \
	 exit $$s

build: venv-5.3
	$(PY53) scripts/build_extension.py --out dist

bench: venv-5.3
	$(PY53) bench/run.py

clean:
	rm -rf build dist out .pytest_cache .ruff_cache .hypothesis
	find . -path ./.venv -prune -o -name __pycache__ -type d -prune -exec rm -rf {} +

distclean: clean
	rm -rf .venv
