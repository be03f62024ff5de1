# Two commands do all the set-up on a fresh Debian machine with Python 3.11:
#   make run    install everything, then run the default workflow on the generated demo scenes
#   make test   install everything, then run the test suite
PY ?= python3
VENV ?= .venv
BIN := $(VENV)/bin
CORES ?= 2
APT_PACKAGES := libusb-1.0-0 libegl1 libgl1 libgl1-mesa-dri libgomp1
STAMP := $(VENV)/.installed

.PHONY: install system-packages run test lint dryrun report bench clean

system-packages:
	@missing=""; for p in $(APT_PACKAGES); do dpkg -s $$p >/dev/null 2>&1 || missing="$$missing $$p"; done; \
	if [ -n "$$missing" ]; then \
	  echo "installing Debian packages:$$missing"; \
	  SUDO=$$( [ "$$(id -u)" = 0 ] || echo sudo ); \
	  $$SUDO apt-get update -qq && DEBIAN_FRONTEND=noninteractive $$SUDO apt-get install -y -qq $$missing; \
	fi

$(STAMP): requirements.txt requirements-nodeps.txt pyproject.toml
	$(MAKE) system-packages
	test -x $(BIN)/python || $(PY) -m venv $(VENV)
	$(BIN)/pip install -q -U pip
	$(BIN)/pip install -r requirements.txt
	$(BIN)/pip install --no-deps -r requirements-nodeps.txt
	$(BIN)/pip install --no-deps -e .
	touch $(STAMP)

install: $(STAMP)

run: install
	$(BIN)/snakemake --cores $(CORES) --configfile config/config.yaml
	$(BIN)/snakemake --cores $(CORES) --configfile config/config.yaml --report results/report.html

dryrun: install
	$(BIN)/snakemake -n --cores $(CORES) --configfile config/config.yaml

test: install
	$(BIN)/ruff check src tests bench
	$(BIN)/python -m pytest -x --durations=15

bench: install
	$(BIN)/python bench/bench_detect_track.py
	$(BIN)/python bench/bench_c2c.py
	@if [ -d benchmarks ]; then $(BIN)/python bench/bench_stages.py; else echo "run 'make run' first for the per-stage timings"; fi

clean:
	rm -rf results logs benchmarks .snakemake
