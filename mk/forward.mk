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
	@inc=$$($(PY) -c 'import sysconfig; print(sysconfig.get_paths()["include"])') && \
	suf=$$($(PY) -c 'import sysconfig; print(sysconfig.get_config_var("EXT_SUFFIX"))') && \
	out=host/rotorlink/forward/_fastmav$$suf && \
	if [ ! -e "$$out" ] || [ $(FORWARD_EXT_SRC) -nt "$$out" ]; then \
	  $(HOST_CC) -std=c11 -Wall -Wextra -Werror -Wshadow -Wconversion -Wno-sign-conversion \
	    -O2 -fno-math-errno -fPIC -shared -I"$$inc" $(FORWARD_EXT_SRC) -o "$$out.tmp" -lm && \
	  mv "$$out.tmp" "$$out"; \
	fi
bench-forward test-py: forward-ext
