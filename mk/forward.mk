# forward: the UDP forwarder and the viewer (issue 7). Tests are pytest
# suites under tests/forward/ (run by test-py); this adds the benchmark.

.PHONY: bench-forward
BENCHES += bench-forward

bench-forward: bootstrap
	@echo "== bench-forward: added latency and maximum forward rate vs MAVProxy (tests/bench/bench_forward.py)"
	@$(PY) tests/bench/bench_forward.py

# The forwarder's optional C helper (host/rotorlink/forward/_fastmav.c: the
# attitude filter and the IMU's MAVLink packing), a CPython extension built in
# place for the venv's Python; attitude.py and mavlink.py fall back to their
# Python code when it is missing. Built before the tests (which run both paths)
# and the benchmark.
#   make forward-ext
FORWARD_EXT_SRC := host/rotorlink/forward/_fastmav.c
.PHONY: forward-ext
forward-ext: bootstrap
	$(call py_ext,$(FORWARD_EXT_SRC),host/rotorlink/forward/_fastmav,-fno-math-errno)
bench-forward test-py: forward-ext
