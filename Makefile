# tracksense: two commands for a fresh clone.
#   make demo   create .venv, install, run the main job on the simulated vehicle
#   make test   create .venv if missing, install with test extras, ruff + the whole suite
PYTHON ?= python3
VENV   := .venv
BIN    := $(VENV)/bin
STAMP  := $(VENV)/.installed
DEMO   ?= demo-out

.PHONY: demo test lint bench bench-sim bench-real bench-read bench-import bench-generalise bench-physics clean recordings

$(BIN)/python:
	$(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip

$(STAMP): pyproject.toml | $(BIN)/python
	$(BIN)/python -m pip install --quiet -e '.[test]'
	touch $(STAMP)

demo: $(STAMP)
	$(BIN)/python -m tracksense.pipeline.demo --out-dir $(DEMO)

lint: $(STAMP)
	$(BIN)/ruff check .
	$(BIN)/ruff format --check .

# pytest exits 5 when it collected nothing: a suite that ran no test has failed.
# Two workers (pytest-xdist), a test file each at a time: its module fixtures built once.
test: $(STAMP) lint
	$(BIN)/python -m pytest -n 2 --dist loadfile; rc=$$?; \
	if [ $$rc -eq 5 ]; then echo "pytest collected no tests" >&2; exit 1; fi; exit $$rc

bench: bench-sim bench-real

bench-sim: $(STAMP)
	$(BIN)/python benchmarks/bench_sim.py

bench-generalise: $(STAMP)
	$(BIN)/python benchmarks/bench_generalise.py

bench-real: $(STAMP)
	$(BIN)/python benchmarks/bench_real.py

bench-physics: $(STAMP)
	OMP_NUM_THREADS=1 $(BIN)/python benchmarks/bench_physics.py

bench-read: $(STAMP)
	$(BIN)/python benchmarks/bench_read.py

bench-import: $(STAMP)
	$(BIN)/python benchmarks/bench_import.py

recordings: $(STAMP)
	$(BIN)/python -m tracksense.pipeline.demo --make-recordings recordings

clean:
	rm -rf $(DEMO) .pytest_cache .ruff_cache build *.egg-info
