# The optional C extensions (protocol/_fastdecode.c, forward/_fastmav.c) under
# AddressSanitizer and UBSan, as the C unit tests run: built into
# $(BUILD)/ext-asan and imported from there (tools/asan_ext.py) by the Python
# tests that drive them hardest (both paths compared on every vector, hostile
# and mutated streams, the filter and packing against the Python reference).
#   make test-ext-asan   (run by test-c; --capture=sys: a sanitizer report, written
#                        to fd 2 as the process aborts, reaches the log)
EXT_ASAN_DIR := $(BUILD)/ext-asan
EXT_ASAN_TESTS := tests/protocol tests/host/test_rx_paths.py tests/forward/test_fastmav.py \
                  tests/forward/test_mavlink_pack.py tests/forward/test_imu_first.py
TEST_TARGETS += test-ext-asan

.PHONY: test-ext-asan
test-ext-asan: bootstrap sim-lib
	@mkdir -p $(EXT_ASAN_DIR)
	@inc=$$($(PY) -c 'import sysconfig; print(sysconfig.get_paths()["include"])') && \
	suf=$$($(PY) -c 'import sysconfig; print(sysconfig.get_config_var("EXT_SUFFIX"))') && \
	for src in $(PROTO_EXT_SRC) $(FORWARD_EXT_SRC); do \
	  $(HOST_CC) -std=c11 -Wall -Wextra -Werror -g -O1 -fno-omit-frame-pointer $(SAN_FLAGS) \
	    -fPIC -shared -I"$$inc" $$src -o $(EXT_ASAN_DIR)/$$(basename $$src .c)$$suf -lm || exit 1; \
	done
	@echo "== the C extensions under ASan+UBSan: $(EXT_ASAN_TESTS)"
	@LD_PRELOAD="$$($(HOST_CC) -print-file-name=libasan.so) $$($(HOST_CC) -print-file-name=libubsan.so)" \
	  ASAN_OPTIONS=detect_leaks=0 PYTHONMALLOC=malloc ROTORLINK_ASAN_EXT_DIR=$(EXT_ASAN_DIR) \
	  PYTHONPATH=$(ROOT)/tools $(PY) -m pytest -q --capture=sys -p asan_ext -p no:cacheprovider $(EXT_ASAN_TESTS)
