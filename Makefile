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

test: $(STAMP)
	MPLBACKEND=Agg $(BIN)/python -m pytest -q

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
