# fw-drivers: board/drivers (sensor and actuator drivers) and board/port/host
# (hal.h on virtual peripherals), with their host unit tests under ASan+UBSan.
#
# Every test links the real drivers and the real host port: the tests play
# the chips through the host port's API (bytes into rings, edges, SPI and
# GPIO callbacks), never by mocking driver internals.

DRV_SRCS  := $(wildcard $(ROOT)/board/drivers/*.c)
DRV_HP    := $(ROOT)/board/port/host/host_port.c
DRV_HDRS  := $(wildcard $(ROOT)/board/drivers/*.h $(ROOT)/board/hal/*.h $(ROOT)/board/port/host/*.h) \
             $(ROOT)/tests/c/test_drv_util.h
DRV_TESTS := $(patsubst $(ROOT)/tests/c/%.c,$(BUILD)/%,$(wildcard $(ROOT)/tests/c/test_drv_*.c \
             $(ROOT)/tests/c/test_host_port.c))

$(BUILD)/test_drv_% : $(ROOT)/tests/c/test_drv_%.c $(DRV_SRCS) $(DRV_HP) $(DRV_HDRS)
	@mkdir -p $(BUILD)
	$(HOST_CC) $(HOST_CFLAGS) $(SAN_FLAGS) $(C_INCLUDES) -I$(ROOT)/tests/c -o $@ \
		$< $(DRV_SRCS) $(DRV_HP) -lm

$(BUILD)/test_host_port : $(ROOT)/tests/c/test_host_port.c $(DRV_SRCS) $(DRV_HP) $(DRV_HDRS)
	@mkdir -p $(BUILD)
	$(HOST_CC) $(HOST_CFLAGS) $(SAN_FLAGS) $(C_INCLUDES) -I$(ROOT)/tests/c -o $@ \
		$< $(DRV_SRCS) $(DRV_HP) -lm

C_TESTS += $(DRV_TESTS)

.PHONY: test-drivers
test-drivers: $(DRV_TESTS)
	@set -e; for t in $(DRV_TESTS); do echo "== $$t"; $$t; done

# ---- benchmark (make bench) --------------------------------------------------
# Driver work per second of full sensor traffic under callgrind, per driver,
# and its share of a 168 MHz Cortex-M4 (tests/bench/bench_drv.py).
DRV_BENCH_CFLAGS := $(filter-out -O1,$(HOST_CFLAGS)) -O2

$(BUILD)/bench_drv: $(ROOT)/tests/bench/bench_drv.c $(DRV_SRCS) $(DRV_HP) $(DRV_HDRS)
	@mkdir -p $(BUILD)
	$(HOST_CC) $(DRV_BENCH_CFLAGS) $(C_INCLUDES) -o $@ $< $(DRV_SRCS) $(DRV_HP) -lm

.PHONY: bench-drivers
bench-drivers: $(BUILD)/bench_drv
	@$(PY) $(ROOT)/tests/bench/bench_drv.py $(BUILD) 1

BENCHES += bench-drivers

# ---- fuzzing (libFuzzer, clang) -------------------------------------------------
FUZZ_DRV_SECONDS ?= 60
FUZZ_DRV_BIN := $(BUILD)/fuzz/fuzz_drv_streams

$(FUZZ_DRV_BIN): $(ROOT)/tests/c/test_drv_fuzz.c $(DRV_SRCS) $(DRV_HP) $(DRV_HDRS)
	@mkdir -p $(BUILD)/fuzz
	clang -std=c11 -g -O1 -Wall -Wextra -Werror -DRL_LIBFUZZER -fsanitize=fuzzer,address,undefined \
		-fno-sanitize-recover=all $(C_INCLUDES) -o $@ $< $(DRV_SRCS) $(DRV_HP) -lm

.PHONY: fuzz-drivers fuzz-drivers-smoke
fuzz-drivers: $(FUZZ_DRV_BIN)
	@mkdir -p $(BUILD)/fuzz/corpus_drv
	$(FUZZ_DRV_BIN) -max_total_time=$(FUZZ_DRV_SECONDS) -max_len=4096 $(BUILD)/fuzz/corpus_drv

fuzz-drivers-smoke: $(FUZZ_DRV_BIN)
	@mkdir -p $(BUILD)/fuzz
	@$(FUZZ_DRV_BIN) -max_total_time=5 -max_len=2048 -seed=1 -print_final_stats=1 \
		> $(BUILD)/fuzz/fuzz_drv_smoke.log 2>&1; rc=$$?; \
		grep -E "stat::number_of_executed_units|ERROR|SUMMARY" $(BUILD)/fuzz/fuzz_drv_smoke.log; \
		exit $$rc

TEST_TARGETS += fuzz-drivers-smoke
