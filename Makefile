# knee-ctl: `make demo` runs the default scenario on the simulated rig in real time; `make
# test-all` runs every test: `make test` (cargo test and pytest but the slow tests, in under five
# minutes) then `make test-slow` (the quick benchmarks and the slow tests); `make lint` the
# formatters, linters and type checkers. All set everything up on first use.

PYTHON ?= python3
VENV := .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.deps-installed
NATIVE := $(VENV)/.native-built
RUST_SOURCES := $(shell find rust firmware_sim -name '*.rs' -o -name '*.toml' 2>/dev/null) Cargo.toml Cargo.lock

.PHONY: demo sim test test-rust test-python test-slow test-all bench bench-quick lint build clean

demo: $(NATIVE)
	$(VENV)/bin/knee-ctl run --duration 10

sim: $(NATIVE)
	$(VENV)/bin/knee-ctl sim --duration 10

# What a developer runs after each change: every test but the slow ones.
test: test-rust test-python

# Release profile, so the test build shares its compiled dependencies with the extension.
# The tick, the layout, the driver and the lockstep also build and test without iceoryx2.
test-rust:
	cargo test --release --workspace --exclude knee-python
	cargo test --release -p knee-dsp --no-default-features --lib --test tick_allocates_nothing

test-python: $(NATIVE)
	$(PY) -m pytest

# The quick benchmarks, then the tests marked slow (over about 2 s each: real runs, long
# lockstep runs, the thesis's reproductions), which `make test` leaves out. The benchmarks run
# here so that one that no longer runs fails the tests, rather than rotting until someone benchmarks.
test-slow: $(NATIVE) bench-quick
	$(PY) -m pytest -m slow

# Every test: what CI runs after make lint.
test-all: test test-slow

build: $(NATIVE)

bench: $(NATIVE)
	$(VENV)/bin/knee-ctl bench all --out runs/bench --force

# Every benchmark at a small size (under a minute), then a check that the report has each one.
bench-quick: $(NATIVE)
	rm -rf runs/bench-quick
	$(VENV)/bin/knee-ctl bench all --quick --out runs/bench-quick
	$(PY) -m bench.check runs/bench-quick

# mypy reads its files and the strict core from pyproject.toml; stubtest needs the built extension.
lint: $(NATIVE)
	$(VENV)/bin/ruff format --check .
	$(VENV)/bin/ruff check .
	$(VENV)/bin/mypy
	cargo fmt --check
	cargo clippy --workspace --all-targets --release -- -D warnings
	$(PY) -m mypy.stubtest knee_ctl._native

$(PY):
	$(PYTHON) -m venv $(VENV)

$(STAMP): pyproject.toml | $(PY)
	$(PY) -m pip install --quiet --upgrade pip
	$(PY) -m pip install --quiet "maturin>=1.9,<2.0" "numpy>=1.26" "matplotlib>=3.8" "rich>=13" \
		"python-can[multicast]==4.6.1" "cantools>=45.1,<46" "mcap>=1.6" "foxglove-sdk==0.30.3" "mcap-protobuf-support>=0.6,<0.7" "msgspec>=0.22,<0.24" \
		"pytest>=8" "pytest-timeout>=2.3" "hypothesis>=6.100" "selenium>=4.20" "jsonschema>=4.23,<5" "websockets>=13" "ruff==0.17.5" "mypy==2.4.1" "scipy-stubs>=1.17.1,<2" "scipy>=1.11" "dask[distributed]>=2026.11" \
		"trimesh>=4.5" "shapely>=2.0" "scikit-image>=0.24" "rtree>=1.3" "libigl>=2.5" "platformdirs>=4" "argcomplete>=3.1"
	touch $@

$(NATIVE): $(STAMP) $(RUST_SOURCES) pyproject.toml
	VIRTUAL_ENV=$(abspath $(VENV)) PATH=$(abspath $(VENV))/bin:$$PATH $(VENV)/bin/maturin develop --release --quiet
	touch $@

clean:
	rm -rf $(VENV) target runs
