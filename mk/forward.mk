# forward: the UDP forwarder and the viewer (issue 7). Tests are pytest
# suites under tests/forward/ (run by test-py); this adds the benchmark.

.PHONY: bench-forward
BENCHES += bench-forward

bench-forward: bootstrap
	@echo "== bench-forward: added latency and maximum forward rate vs MAVProxy (tests/bench/bench_forward.py)"
	@$(PY) tests/bench/bench_forward.py
