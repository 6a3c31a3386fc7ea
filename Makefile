# Two commands set up a fresh machine:
#   make run    create .venv, install pilefit, run the pipeline on the built-in synthetic dataset
#   make test   create .venv, install pilefit with test extras, run the whole test suite
PYTHON ?= python3
VENV   ?= .venv
BIN    := $(VENV)/bin
CORES  ?= 2

.PHONY: run test test-fast venv sysdeps slurm-conf bench clean jsdeps blender-venv

$(BIN)/.installed: pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(BIN)/pip install -q --upgrade pip
	$(BIN)/pip install -q -e '.[test,slurm]'
	touch $@

venv: $(BIN)/.installed

run: venv
	$(BIN)/snakemake --cores $(CORES) --workflow-profile workflow/profiles/default
	$(BIN)/snakemake --cores $(CORES) --workflow-profile workflow/profiles/default --report results/report.html

# System packages some tests need: headless Chromium (browser tests), munge + SLURM (the
# single-node SLURM test) and libLLVM 19 (Mitsuba's LLVM variant). Installed when running as root with apt; otherwise those tests skip
# with a reason. The tests install nothing themselves.
# libllvm19: Mitsuba's llvm_ad_rgb variant aborts with Debian 12's default libLLVM 15 (and 16).
SYSDEPS := chromium munge slurmctld slurmd slurm-client libllvm19
sysdeps:
	@missing=""; \
	for b in chromium munged slurmctld slurmd sbatch; do command -v $$b >/dev/null || missing=yes; done; \
	ldconfig -p 2>/dev/null | grep -q 'libLLVM.so.19\|libLLVM-19' || missing=yes; \
	if [ -n "$$missing" ] && [ "$$(id -u)" = 0 ] && command -v apt-get >/dev/null; then \
		echo "installing $(SYSDEPS) for the browser and SLURM tests"; \
		apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq --no-install-recommends \
			$(SYSDEPS) >/dev/null; \
	fi

# The single-node SLURM test's configuration (needs root and sysdeps' SLURM): a munge key and
# /etc/slurm/slurm.conf for one node on localhost, written by .ci/slurm-conf.sh; it leaves a
# slurm.conf it did not write alone. Without them the SLURM test skips, saying which is missing.
slurm-conf: sysdeps
	@.ci/slurm-conf.sh

# Test-only installs, kept out of `make run`: the optional Python extras, the npm tools of the
# glTF tests (Khronos gltf-validator, three.js; tests/js/package-lock.json) and Blender's bpy
# in its own venv (bpy 5.0.1 requires numpy<2, pilefit numpy>=2). Without npm the JS tests skip.
BLENDER_VENV ?= .venv-blender
# One pip run for `make test` in a fresh clone (one resolution, one editable build): the
# packages of `make run` and the test extras together; `make run`'s stamp is set with it.
$(BIN)/.installed-test: pyproject.toml
	@test -x $(BIN)/pip || { echo "$(PYTHON) -m venv $(VENV)"; $(PYTHON) -m venv $(VENV) && $(BIN)/pip install -q --upgrade pip; }
	$(BIN)/pip install -q -e '.[test,slurm,mitsuba,gltf]'
	touch $(BIN)/.installed $@

jsdeps: tests/js/node_modules/.installed
tests/js/node_modules/.installed: tests/js/package-lock.json
	@if command -v npm >/dev/null; then npm ci --prefix tests/js --no-audit --no-fund && touch $@; \
	else echo "npm not found: the glTF validator and three.js tests will skip"; fi

blender-venv: $(BLENDER_VENV)/bin/.installed
$(BLENDER_VENV)/bin/.installed: tests/blender/requirements.txt
	$(PYTHON) -m venv $(BLENDER_VENV)
	$(BLENDER_VENV)/bin/pip install -q -r tests/blender/requirements.txt
	touch $@

# Two workers (pytest-xdist); each test file runs whole on one of them, the workflow files on
# one together (they share the session's pipeline run): tests/conftest.py.
# The installs are independent of each other (pip, the Blender venv, npm, apt): a sub-make
# runs them side by side (TEST_DEPS_JOBS), then the tests run.
TEST_WORKERS ?= 2
TEST_DEPS_JOBS ?= 4
test:
	@$(MAKE) --no-print-directory -j$(TEST_DEPS_JOBS) test-deps
	$(BIN)/python -m pytest -n $(TEST_WORKERS) --dist loadgroup

.PHONY: test-deps
test-deps: $(BIN)/.installed-test jsdeps blender-venv slurm-conf

test-fast: venv
	$(BIN)/python -m pytest -m "not slow"

bench: venv
	$(BIN)/python benchmarks/bench_model.py

# docs/ablation.md: registration and the light-transport terms, row by row (benchmarks/ablation.py)
.PHONY: ablation
ablation: venv
	$(BIN)/python benchmarks/ablation.py

clean:
	rm -rf results/* .snakemake
	touch results/.gitkeep
