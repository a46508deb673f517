# Set-up is part of every target: a fresh clone needs nothing but `make test` or `make demo`.
# What gets installed is requirements/lock.txt (exact versions and hashes, made by `make lock`),
# never whatever the package index serves today; pyproject.toml keeps the library's ranges.
PYTHON ?= python3
VENV   ?= .venv
PY     := $(VENV)/bin/python
STAMP  := $(VENV)/.installed-stamp
LOCK   := requirements/lock.txt
# The lock's installer, uv (pinned and hashed like the lock): about 10 s for the lock where
# pip takes about 2.5 minutes. It does not read pip's configuration, so the find-links of
# pip's (this machine's torch CPU build lies on disk there) are passed on to it.
BOOTSTRAP := requirements/bootstrap.txt
FIND_LINKS := $(shell $(PYTHON) -m pip config get global.find-links 2>/dev/null) $(PIP_FIND_LINKS)
# The extras that make installs; the lock is compiled for exactly these (tests/test_lock.py reads this line).
EXTRAS := dev,render,control,train,ray,bench,fast
# The lock's own tool, in a venv of its own so that it never enters the lock.
LOCK_VENV  ?= .venv-lock
PIP_TOOLS  ?= pip-tools==7.6.2
# `make lock` refreshes every pin to the newest release in range; `make lock LOCK_UPGRADE=`
# only re-resolves what pyproject.toml changed and keeps the other pins.
LOCK_UPGRADE ?= --upgrade
export SDL_VIDEODRIVER ?= dummy
export MPLBACKEND ?= Agg

.PHONY: test lint demo bench install lock clean

# A new lock gets a new venv: installing over an old one would keep packages the lock dropped.
# --no-deps everywhere: the lock is complete (pip check proves it), so nothing is resolved;
# --require-hashes: every file is the one the lock names; the candidates of every index are
# compared (unsafe-best-match) because the lock's hash, not the index order, picks the file;
# --no-build-isolation: the package is built with the lock's setuptools, not today's.
$(STAMP): $(LOCK) $(BOOTSTRAP) pyproject.toml Makefile
	$(PYTHON) -c "import sys, re; want = re.search(r'with Python (\d+\.\d+)', open('$(LOCK)').read()).group(1); \
	have = '%d.%d' % sys.version_info[:2]; \
	sys.exit(0 if have == want else f'$(LOCK) is for Python {want}, but $(PYTHON) is {have}: pass PYTHON=python{want}')"
	rm -rf $(VENV)
	$(PYTHON) -m venv $(VENV)
	$(PY) -m pip install -q --no-deps --require-hashes -r $(BOOTSTRAP)
	$(VENV)/bin/uv pip install -q --python $(PY) --no-deps --require-hashes --index-strategy unsafe-best-match \
		$(foreach d,$(sort $(FIND_LINKS)),--find-links $(d)) -r $(LOCK)
	$(PY) -m pip install -q --no-deps --no-build-isolation -e .
	$(PY) -m pip check
	touch $(STAMP)

install: $(STAMP)

# torch is held at the CPU build 2.13.0 (requirements/constraints.in): this machine's pip
# configuration finds it on disk, while the newest torch would bring a multi-GB CUDA build
# and its nvidia-* packages. The check after compiling refuses such a lock.
lock:
	test -x $(LOCK_VENV)/bin/pip-compile || { $(PYTHON) -m venv $(LOCK_VENV) && $(LOCK_VENV)/bin/pip install -q "$(PIP_TOOLS)"; }
	$(LOCK_VENV)/bin/pip-compile -q $(LOCK_UPGRADE) --extra $(EXTRAS) --all-build-deps --allow-unsafe \
		--strip-extras --generate-hashes --no-emit-index-url --no-emit-find-links \
		--constraint requirements/constraints.in --output-file $(LOCK) pyproject.toml
	$(LOCK_VENV)/bin/pip-compile -q $(LOCK_UPGRADE) --generate-hashes --allow-unsafe --strip-extras \
		--no-emit-index-url --no-emit-find-links --output-file $(BOOTSTRAP) requirements/bootstrap.in
	! grep -iE '^(nvidia-|triton==)' $(LOCK) || { echo "$(LOCK) pulls a CUDA build of torch: see requirements/constraints.in"; exit 1; }

# Static checks first (configured in pyproject.toml): ruff, then mypy (its cache, .mypy_cache,
# makes a second run take seconds).
lint: $(STAMP)
	$(VENV)/bin/ruff check .
	$(VENV)/bin/mypy

# The tests need the numba kernels compiled; mypy runs on one core, so the kernels are
# compiled into their on-disk caches on the other meanwhile (tests/compile_kernels.py) and
# the two test workers load them instead of both compiling them.
test: $(STAMP)
	$(VENV)/bin/ruff check .
	$(PY) tests/compile_kernels.py & compiling=$$!; $(VENV)/bin/mypy; status=$$?; \
		wait $$compiling || status=1; exit $$status
	$(PY) -m pytest -q -n 2 --dist worksteal --durations=15

demo: $(STAMP)
	$(VENV)/bin/safetime demo

bench: $(STAMP)
	$(PY) benchmarks/bench_safetime.py
	$(PY) benchmarks/bench_env.py
	$(PY) benchmarks/bench_shield.py
	$(PY) benchmarks/bench_vector.py

clean:
	rm -rf $(VENV) $(LOCK_VENV) build dist *.egg-info out
