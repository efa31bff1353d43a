# The bench runner's figures (issue 6): sampling rate, settle times against a
# fixed dwell, abort latency, fit accuracy and interval coverage on the
# emulator's stand rig.
.PHONY: bench-bench
BENCHES += bench-bench
bench-bench: bootstrap
	@$(PY) tests/bench/bench_bench.py
