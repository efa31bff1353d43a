# sim: the board emulator's shared library (issue 4).
#
# The firmware core, the real drivers and the host port, plus the emulator's
# device models (sim/models) and engine/physics (sim/engine), built with the
# host compiler at -O2 into one shared library that sim/lib.py loads with
# ctypes. -fvisibility=hidden: only the SIM_API symbols of
# sim/engine/sim_api.h are exported, so no firmware name binds to libc's.

SIM_BUILD     := $(BUILD)/sim
SIM_LIB       := $(SIM_BUILD)/librotorlink_sim.so
SIM_C_SRCS    := $(wildcard $(ROOT)/sim/engine/*.c $(ROOT)/sim/models/*.c)
SIM_C_HDRS    := $(wildcard $(ROOT)/sim/engine/*.h $(ROOT)/sim/models/*.h)
SIM_FW_SRCS   := $(wildcard $(ROOT)/board/core/*.c $(ROOT)/board/drivers/*.c $(ROOT)/board/port/host/*.c)
SIM_FW_HDRS   := $(wildcard $(ROOT)/board/core/*.h $(ROOT)/board/drivers/*.h $(ROOT)/board/hal/*.h \
                   $(ROOT)/board/port/host/*.h)
# Optimised (-O2) and warnings as errors like every other build, including
# -O2's flow-based -Wmaybe-uninitialized.
SIM_CFLAGS    := $(filter-out -O1 -g,$(HOST_CFLAGS)) -O2 -fPIC \
                 -fvisibility=hidden -DCFG_PLATFORM=1
SIM_INCLUDES  := $(C_INCLUDES) -I$(ROOT)/sim/engine -I$(ROOT)/sim/models

.PHONY: sim-lib bench-sim
sim-lib: $(SIM_LIB)

$(SIM_LIB): $(SIM_C_SRCS) $(SIM_FW_SRCS) $(SIM_C_HDRS) $(SIM_FW_HDRS) $(ROOT)/mk/sim.mk
	@mkdir -p $(SIM_BUILD)
	$(HOST_CC) $(SIM_CFLAGS) $(SIM_INCLUDES) -shared -o $@.tmp $(filter %.c,$^) -lz -lm
	@mv -f $@.tmp $@

# Device models under ASan+UBSan, driven through the real drivers.
$(BUILD)/test_sim_models: $(ROOT)/tests/sim/test_sim_models.c $(SIM_C_SRCS) $(SIM_FW_SRCS) \
		$(SIM_C_HDRS) $(SIM_FW_HDRS)
	@mkdir -p $(BUILD)
	$(HOST_CC) $(HOST_CFLAGS) $(SAN_FLAGS) $(SIM_INCLUDES) -DCFG_PLATFORM=1 -o $@ $(filter %.c,$^) -lz -lm

ifneq ($(wildcard $(ROOT)/tests/sim/test_sim_models.c),)
C_TESTS += $(BUILD)/test_sim_models
endif

bench-sim: bootstrap $(SIM_LIB)
	@$(PY) tests/bench/bench_sim.py

ifneq ($(wildcard $(ROOT)/tests/bench/bench_sim.py),)
BENCHES += bench-sim
endif
