# proto-c: the C side of the wire contract (issue 2): the generated codec
# (board/core/proto_gen.[ch] from protocol/catalogue.toml), the framing
# (board/core/proto_frame.[ch]), their host unit tests, the golden-vector
# suite, the libFuzzer target and the callgrind benchmark.

PROTO_C_SRC := board/core/proto_frame.c board/core/proto_gen.c
PROTO_C_HDR := board/core/proto_frame.h board/core/proto_gen.h
PROTO_BUILD := $(BUILD)/proto

# The golden vectors (protocol/vectors/*.json, written by proto-py); until the
# first file exists, the C suite runs its own development vectors.
PROTO_VECTOR_JSON := $(sort $(wildcard protocol/vectors/*.json))
ifeq ($(strip $(PROTO_VECTOR_JSON)),)
PROTO_VECTOR_JSON := tests/c/dev_vectors.json
endif
PROTO_VECTORS_H := $(PROTO_BUILD)/proto_vectors.h

GENERATED += board/core/proto_gen.h board/core/proto_gen.c
C_TESTS += $(BUILD)/test_proto_frame $(BUILD)/test_proto_gen $(BUILD)/test_proto_gen_dir \
           $(BUILD)/test_proto_vectors
TEST_TARGETS += proto-arm-check proto-gen-selftest fuzz-proto-smoke
BENCHES += bench-proto-c

PROTO_TEST_CC = $(HOST_CC) $(HOST_CFLAGS) $(SAN_FLAGS) $(C_INCLUDES) -I$(ROOT)/tests/c

$(BUILD)/test_proto_frame: tests/c/test_proto_frame.c tests/c/test_proto_util.h $(PROTO_C_SRC) $(PROTO_C_HDR)
	@mkdir -p $(@D)
	$(PROTO_TEST_CC) -o $@ $(filter %.c,$^)

$(BUILD)/test_proto_gen: tests/c/test_proto_gen.c tests/c/test_proto_util.h board/core/proto_gen.c board/core/proto_gen.h
	@mkdir -p $(@D)
	$(PROTO_TEST_CC) -o $@ $(filter %.c,$^)

# The board's build of the dispatchers (only its own directions).
PROTO_BOARD_DIRS := -DCFG_PROTO_PACK_HOST_TO_BOARD=0 -DCFG_PROTO_UNPACK_BOARD_TO_HOST=0
$(BUILD)/test_proto_gen_dir: tests/c/test_proto_gen_dir.c tests/c/test_proto_util.h board/core/proto_gen.c board/core/proto_gen.h
	@mkdir -p $(@D)
	$(PROTO_TEST_CC) $(PROTO_BOARD_DIRS) -o $@ $(filter %.c,$^)

$(PROTO_VECTORS_H): tests/c/vectors_to_c.py protocol/gen.py protocol/catalogue.toml $(PROTO_VECTOR_JSON) | bootstrap
	@mkdir -p $(@D)
	$(PY) tests/c/vectors_to_c.py -o $@ --corpus $(PROTO_BUILD)/fuzz_seeds $(PROTO_VECTOR_JSON)

$(BUILD)/test_proto_vectors: tests/c/test_proto_vectors.c tests/c/test_proto_util.h $(PROTO_VECTORS_H) $(PROTO_C_SRC) $(PROTO_C_HDR)
	@mkdir -p $(@D)
	$(PROTO_TEST_CC) -I$(PROTO_BUILD) -o $@ $(filter %.c,$^)

# The codec must build warning-free for the board too (-Os, Cortex-M4).
ARM_CC ?= arm-none-eabi-gcc
PROTO_ARM_CFLAGS := -std=c11 -Wall -Wextra -Werror -Wshadow -Wconversion -Wno-sign-conversion \
                    -mcpu=cortex-m4 -mthumb -mfloat-abi=hard -mfpu=fpv4-sp-d16 -Os \
                    -ffunction-sections -fdata-sections
.PHONY: proto-arm-check
proto-arm-check:
	@mkdir -p $(PROTO_BUILD)/arm
	@for f in $(PROTO_C_SRC); do \
	  $(ARM_CC) $(PROTO_ARM_CFLAGS) -I$(ROOT)/board/core -c $$f -o $(PROTO_BUILD)/arm/$$(basename $$f .c).o || exit 1; \
	done
	@$(ARM_CC) $(PROTO_ARM_CFLAGS) $(PROTO_BOARD_DIRS) -I$(ROOT)/board/core -c board/core/proto_gen.c \
	  -o $(PROTO_BUILD)/arm/proto_gen_board_dirs.o
	@echo "proto-arm-check: $(PROTO_C_SRC) build warning-free for cortex-m4 -Os:"
	@arm-none-eabi-size $(PROTO_BUILD)/arm/*.o

# gen.py --check catches stale C output; the C emitter's catalogue errors;
# the development vectors match the catalogue.
.PHONY: proto-gen-selftest
proto-gen-selftest: | bootstrap
	@$(PY) tests/c/proto_gen_selftest.py
	@$(PY) tests/c/make_dev_vectors.py --check

# ---- libFuzzer ---------------------------------------------------------------
FUZZ_CC ?= clang
FUZZ_SECONDS ?= 600
FUZZ_SMOKE_SECONDS ?= 15
PROTO_FUZZ := $(PROTO_BUILD)/fuzz_proto_rx
PROTO_FUZZ_CORPUS := $(PROTO_BUILD)/fuzz_corpus

$(PROTO_FUZZ): tests/fuzz/fuzz_proto_rx.c $(PROTO_C_SRC) $(PROTO_C_HDR)
	@mkdir -p $(@D)
	$(FUZZ_CC) -std=c11 -g -O1 -fsanitize=fuzzer,address,undefined -fno-sanitize-recover=all \
	  -Wall -Wextra -Werror -I$(ROOT)/board/core -o $@ $(filter %.c,$^)

.PHONY: fuzz-proto-smoke fuzz
# A fixed seed and a fresh corpus (the vectors' streams), so the smoke run is
# repeatable; the longer run keeps its corpus in build/proto/fuzz_corpus.
fuzz-proto-smoke: $(PROTO_FUZZ) $(PROTO_VECTORS_H)
	@rm -rf $(PROTO_BUILD)/fuzz_smoke && mkdir -p $(PROTO_BUILD)/fuzz_smoke
	@echo "== fuzz-proto-smoke ($(FUZZ_SMOKE_SECONDS) s, seed 1)"
	@$(PROTO_FUZZ) -seed=1 -max_total_time=$(FUZZ_SMOKE_SECONDS) -max_len=4096 \
	  -artifact_prefix=$(PROTO_BUILD)/fuzz-smoke- \
	  -print_final_stats=1 $(PROTO_BUILD)/fuzz_smoke $(PROTO_BUILD)/fuzz_seeds 2>&1 \
	  | grep -E '^(stat::number_of_executed_units|stat::new_units_added|==|INFO: Running with|SUMMARY|Done)|ERROR|failed|Test unit written' ; \
	  exit $${PIPESTATUS[0]}

fuzz: $(PROTO_FUZZ) $(PROTO_VECTORS_H)
	@mkdir -p $(PROTO_FUZZ_CORPUS)
	$(PROTO_FUZZ) -max_total_time=$(FUZZ_SECONDS) -max_len=4096 -print_final_stats=1 \
	  -artifact_prefix=$(PROTO_BUILD)/fuzz- \
	  $(PROTO_FUZZ_CORPUS) $(PROTO_BUILD)/fuzz_seeds

# ---- benchmark ---------------------------------------------------------------
.PHONY: bench-proto-c
bench-proto-c: | bootstrap
	@$(PY) tests/bench/bench_proto_c.py
