# Two commands set up a fresh machine:
#   make run    create .venv, install pilefit, run the pipeline on the built-in synthetic dataset
#   make test   create .venv, install pilefit with test extras, run the whole test suite
PYTHON ?= python3
VENV   ?= .venv
BIN    := $(VENV)/bin
CORES  ?= 2

.PHONY: run test test-fast venv sysdeps bench clean

$(BIN)/.installed: pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(BIN)/pip install -q --upgrade pip
	$(BIN)/pip install -q -e '.[test,slurm]'
	touch $@

venv: $(BIN)/.installed

run: venv
	$(BIN)/snakemake --cores $(CORES) --workflow-profile workflow/profiles/default
	$(BIN)/snakemake --cores $(CORES) --workflow-profile workflow/profiles/default --report results/report.html

# System packages some tests need: headless Chromium (browser tests) and munge + SLURM (the
# single-node SLURM test). Installed when running as root with apt; otherwise those tests skip
# with a reason. The tests install nothing themselves.
SYSDEPS := chromium munge slurmctld slurmd slurm-client
sysdeps:
	@missing=""; \
	for b in chromium munged slurmctld slurmd sbatch; do command -v $$b >/dev/null || missing=yes; done; \
	if [ -n "$$missing" ] && [ "$$(id -u)" = 0 ] && command -v apt-get >/dev/null; then \
		echo "installing $(SYSDEPS) for the browser and SLURM tests"; \
		apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq --no-install-recommends \
			$(SYSDEPS) >/dev/null; \
	fi

test: venv sysdeps
	$(BIN)/python -m pytest

test-fast: venv
	$(BIN)/python -m pytest -m "not slow"

bench: venv
	$(BIN)/python benchmarks/bench_model.py

clean:
	rm -rf results/* .snakemake
	touch results/.gitkeep
