# Two commands set prs3opt up on a fresh machine: `make run` and `make test`.
PYTHON ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed

.PHONY: run test lint bench clean

$(STAMP): pyproject.toml
	test -x $(BIN)/python || $(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip
	$(BIN)/python -m pip install --quiet -e '.[test]'
	touch $(STAMP)

run: $(STAMP)
	MPLBACKEND=Agg $(BIN)/prs3opt plan configs/exercises/circumduction.yaml --out out/plan

# The suite on the machine's cores, at most 2 (pytest-xdist; serial on one core). worksteal:
# each worker runs its half in order (a module's fixtures built once) and an idle worker
# takes tests from the other's end. TEST_WORKERS=0 runs it in this process.
TEST_WORKERS ?= $(shell n=$$(getconf _NPROCESSORS_ONLN 2>/dev/null || echo 1); \
	if [ "$$n" -ge 2 ]; then echo 2; else echo 0; fi)

test: $(STAMP)
	MPLBACKEND=Agg $(BIN)/python -m pytest -q -n $(TEST_WORKERS) --dist worksteal

lint: $(STAMP)
	$(BIN)/ruff check prs3opt tests benchmarks

bench: $(STAMP)
	MPLBACKEND=Agg $(BIN)/python benchmarks/bench_dynamics.py
	MPLBACKEND=Agg $(BIN)/python benchmarks/bench_ocp.py
	MPLBACKEND=Agg $(BIN)/python benchmarks/bench_time_optimal.py
	MPLBACKEND=Agg $(BIN)/python benchmarks/bench_topp.py
	MPLBACKEND=Agg $(BIN)/python benchmarks/bench_identify.py
	MPLBACKEND=Agg $(BIN)/python benchmarks/bench_sessions.py

clean:
	rm -rf $(VENV) out
