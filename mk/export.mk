# export: MCAP, Parquet, tlog and the live Foxglove feed (host/rotorlink/export).
# Its tests are plain pytest suites under tests/export/ (run by test-py); this
# fragment adds the conversion benchmark.

.PHONY: bench-export
BENCHES += bench-export

bench-export: bootstrap
	@echo "== bench-export: conversion speed to MCAP, Parquet and tlog (tests/bench/bench_export.py)"
	@$(PY) tests/bench/bench_export.py
