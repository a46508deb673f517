# Set-up is part of every target: a fresh clone needs nothing but `make test` or `make demo`.
PYTHON ?= python3
VENV   ?= .venv
PY     := $(VENV)/bin/python
STAMP  := $(VENV)/.installed-stamp
export SDL_VIDEODRIVER ?= dummy
export MPLBACKEND ?= Agg

.PHONY: test demo bench install clean

$(STAMP): pyproject.toml Makefile
	$(PYTHON) -m venv $(VENV)
	# torch first and pinned: the CPU build of 2.13.0 is on this machine's disk, while an
	# unpinned torch (pulled in by stable-baselines3) would download a 5.5 GB CUDA build.
	$(PY) -m pip install -q "torch==2.13.0"
	$(PY) -m pip install -q -e ".[dev,render,control,train,ray,bench,fast]"
	touch $(STAMP)

install: $(STAMP)

test: $(STAMP)
	$(PY) -m pytest -q -n 2 --durations=15

demo: $(STAMP)
	$(VENV)/bin/safetime demo

bench: $(STAMP)
	$(PY) benchmarks/bench_safetime.py
	$(PY) benchmarks/bench_env.py
	$(PY) benchmarks/bench_shield.py

clean:
	rm -rf $(VENV) build dist *.egg-info out
