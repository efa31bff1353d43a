# host: the Python host library and CLI (issue 5). Its tests are plain
# pytest suites under tests/host/ (run by test-py); this fragment adds the
# benchmark.

.PHONY: bench-host
BENCHES += bench-host

bench-host: bootstrap
	@echo "== bench-host: command round trip and telemetry intake (tests/bench/bench_host.py)"
	@$(PY) tests/bench/bench_host.py
