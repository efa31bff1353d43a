# fw-core: the firmware's portable core (board/core, except proto_*).
#
# Host unit tests of the core: built with ASan+UBSan against the host port
# (board/port/host) and the real drivers, appended to C_TESTS.

CORE_SRCS     := $(filter-out $(ROOT)/board/core/proto_%,$(wildcard $(ROOT)/board/core/*.c))
CORE_PROTO    := $(ROOT)/board/core/proto_gen.c $(ROOT)/board/core/proto_frame.c
CORE_DRV_SRCS := $(wildcard $(ROOT)/board/drivers/*.c)
CORE_HP_SRCS  := $(wildcard $(ROOT)/board/port/host/*.c)
CORE_HDRS     := $(wildcard $(ROOT)/board/core/*.h $(ROOT)/board/drivers/*.h $(ROOT)/board/hal/*.h \
                   $(ROOT)/board/port/host/*.h) $(ROOT)/tests/c/test_core_util.h
# The host build reports platform HOST_EMULATOR in HELLO.
CORE_TEST_DEFS := -DCFG_PLATFORM=1
CORE_ALL_SRCS := $(CORE_SRCS) $(CORE_PROTO) $(CORE_DRV_SRCS) $(CORE_HP_SRCS)

# Pure state machines (arming, failsafe, scheduler, image check).
$(BUILD)/test_core_arm: $(ROOT)/tests/c/test_core_arm.c $(ROOT)/board/core/arm.c \
		$(ROOT)/board/core/tlm.c $(ROOT)/board/core/img.c $(CORE_PROTO) $(CORE_HDRS)
	@mkdir -p $(BUILD)
	$(HOST_CC) $(HOST_CFLAGS) $(SAN_FLAGS) $(C_INCLUDES) $(CORE_TEST_DEFS) -o $@ \
		$(filter %.c,$^) -lm

# Outputs: channel config, clamping, resolution onto the PWM driver and host port.
$(BUILD)/test_core_out: $(ROOT)/tests/c/test_core_out.c $(ROOT)/board/core/out.c \
		$(ROOT)/board/drivers/pwm.c $(ROOT)/board/drivers/drv_common.c $(CORE_HP_SRCS) $(CORE_HDRS)
	@mkdir -p $(BUILD)
	$(HOST_CC) $(HOST_CFLAGS) $(SAN_FLAGS) $(C_INCLUDES) $(CORE_TEST_DEFS) -o $@ \
		$(filter %.c,$^) -lm

# The whole firmware (core + drivers + host port) through its link.
$(BUILD)/test_core_app: $(ROOT)/tests/c/test_core_app.c $(CORE_ALL_SRCS) $(CORE_HDRS)
	@mkdir -p $(BUILD)
	$(HOST_CC) $(HOST_CFLAGS) $(SAN_FLAGS) $(C_INCLUDES) $(CORE_TEST_DEFS) -o $@ \
		$(filter %.c,$^) -lm

C_TESTS += $(BUILD)/test_core_arm $(BUILD)/test_core_out $(BUILD)/test_core_app

# ---- benchmarks (make bench) ------------------------------------------------
# Built like the host firmware of the emulator: optimised, no sanitizers.
CORE_BENCH_CFLAGS := $(filter-out -O1,$(HOST_CFLAGS)) -O2
CORE_BENCH_SRCS   := $(ROOT)/tests/bench/bench_board_models.c $(CORE_ALL_SRCS)

$(BUILD)/bench_board_latency: $(ROOT)/tests/bench/bench_board_latency.c $(CORE_BENCH_SRCS) \
		$(ROOT)/tests/bench/bench_board_models.h $(CORE_HDRS)
	@mkdir -p $(BUILD)
	$(HOST_CC) $(CORE_BENCH_CFLAGS) $(C_INCLUDES) $(CORE_TEST_DEFS) -o $@ $(filter %.c,$^) -lm

$(BUILD)/bench_board_loop: $(ROOT)/tests/bench/bench_board_loop.c $(CORE_BENCH_SRCS) \
		$(ROOT)/tests/bench/bench_board_models.h $(CORE_HDRS)
	@mkdir -p $(BUILD)
	$(HOST_CC) $(CORE_BENCH_CFLAGS) $(C_INCLUDES) $(CORE_TEST_DEFS) -o $@ $(filter %.c,$^) -lm

.PHONY: bench-board-latency bench-board-loop
bench-board-latency: $(BUILD)/bench_board_latency
	@$(BUILD)/bench_board_latency 2000

# Instructions inside app_poll per second of board time under callgrind, and
# their share of a 168 MHz Cortex-M4 (tests/bench/bench_board_loop.py).
bench-board-loop: $(BUILD)/bench_board_loop
	@$(PY) $(ROOT)/tests/bench/bench_board_loop.py $(BUILD) 2

BENCHES += bench-board-latency bench-board-loop
