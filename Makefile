# Quick start: `make demo` (set up + run the demo), `make test` (set up + run the tests).
.PHONY: setup demo test lint bench

setup:
	@bash scripts/setup.sh

demo: setup
	.venv/bin/lpdt demo

test: setup
	.venv/bin/python -m pytest -n auto

lint: setup
	.venv/bin/ruff check src tests benchmarks

bench: setup
	.venv/bin/python benchmarks/throughput.py
