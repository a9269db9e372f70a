# offroad: build, demo, tests and benchmarks. `make test` is what CI runs (.ci/run).
SHELL := /bin/bash
.SHELLFLAGS := -eu -o pipefail -c

VENV := .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.dev-requirements.stamp

# cargo builds pyo3 for the venv's interpreter: the same one maturin uses (so the two do not
# keep rebuilding pyo3 for different interpreters) and not whatever `python3` cargo would find.
export PYO3_PYTHON := $(CURDIR)/$(VENV)/bin/python
# Rust test binaries that link libpython must load the one that interpreter belongs to; pyenv's
# lives outside the loader's search path (and a system libpython3.11 may shadow it).
PY_LIBDIR = $(shell $(PY) -c 'import sysconfig; print(sysconfig.get_config_var("LIBDIR") or "")')
WITH_LIBPYTHON = LD_LIBRARY_PATH="$(PY_LIBDIR)$${LD_LIBRARY_PATH:+:$$LD_LIBRARY_PATH}"

.PHONY: setup browser portable demo test bench

$(PY):
	python3 -m venv $(VENV)

# Reinstall the pinned dev requirements only when the file changed (or the venv is new).
$(STAMP): requirements/dev.txt | $(PY)
	$(PY) -m pip install -q -r requirements/dev.txt
	touch $@

setup: $(STAMP)
	VIRTUAL_ENV=$(CURDIR)/$(VENV) $(VENV)/bin/maturin develop --release -q

# Debian's chromium and chromedriver, for the labelling tool's browser test (which skips
# without them): installed with apt-get when missing, as root or with passwordless sudo. Under
# CI (CI=true) a failed install fails the run rather than letting the test skip unseen.
SUDO := $(shell [ "$$(id -u)" = 0 ] || echo sudo -n)
browser:
	@if command -v chromium >/dev/null && command -v chromedriver >/dev/null; then \
	  exit 0; \
	elif ! command -v apt-get >/dev/null; then \
	  echo "browser: no chromium/chromedriver and no apt-get: tests/test_label_browser.py skips"; \
	elif $(SUDO) env DEBIAN_FRONTEND=noninteractive apt-get update -qq \
	    && $(SUDO) env DEBIAN_FRONTEND=noninteractive apt-get install -y -qq \
	      --no-install-recommends chromium chromium-driver >/dev/null; then \
	  echo "browser: installed $$(chromium --version 2>/dev/null)"; \
	elif [ "$${CI:-}" = true ]; then \
	  echo "browser: apt-get could not install chromium chromium-driver" >&2; exit 1; \
	else \
	  echo "browser: apt-get could not install chromium chromium-driver:" \
	    "tests/test_label_browser.py skips"; \
	fi

# The pure-Rust core must also build for aarch64 (Jetson-class robot computers), where none of
# the x86 kernels exist: clippy for that target, warnings as errors, with the tests and
# benches. rustup adds the target's standard library when it is missing; under CI a failed
# download fails the run rather than skipping the check unseen.
AARCH64 := aarch64-unknown-linux-gnu
portable:
	@if rustup target list --installed 2>/dev/null | grep -qx $(AARCH64) \
	    || rustup target add $(AARCH64) >/dev/null 2>&1; then \
	  cargo clippy -q -p planner_core --all-targets --target $(AARCH64) -- -D warnings; \
	elif [ "$${CI:-}" = true ]; then \
	  echo "portable: rustup could not add $(AARCH64)" >&2; exit 1; \
	else \
	  echo "portable: no $(AARCH64) standard library (rustup target add $(AARCH64)): skipped"; \
	fi

demo: setup
	$(VENV)/bin/offroad demo --out out/demo

test: setup browser
	cargo fmt --all -- --check
	$(WITH_LIBPYTHON) cargo clippy --workspace --all-targets -- -D warnings
	$(MAKE) --no-print-directory portable
	RUSTDOCFLAGS="-D warnings" cargo doc -q --no-deps --workspace
	$(WITH_LIBPYTHON) cargo test --workspace
	$(VENV)/bin/ruff check python tests
	$(VENV)/bin/mypy
	$(PY) -m mypy.stubtest offroad._planner
	$(VENV)/bin/pytest -q

bench: setup
	$(WITH_LIBPYTHON) cargo bench
	$(VENV)/bin/offroad bench voxelize
	$(VENV)/bin/offroad bench dstar
	$(VENV)/bin/offroad bench hybrid
	$(VENV)/bin/offroad bench segment
	$(VENV)/bin/offroad bench camera
	$(VENV)/bin/offroad bench movingai
