# The caic core: builds and tests with make alone, no Python.
#   make test    C unit tests: double (floating-point exceptions trapped), float, and sanitizer
#                (address, undefined, float-divide-by-zero)
#   make cross   Cortex-M4F float build, size and stack figures, tests on an emulated mps2-an386
#   make bench   the per-actuator-step timing of the core, -O3 (bench/bench_cycle.py runs it)
CC ?= cc
BUILD ?= build
SRC := src/caic_aic.c src/caic_pid.c src/caic_kin.c src/caic_coord.c src/caic_frame.c src/caic_sup.c src/caic_status.c
TESTS := tests/test_main.c tests/ctest.c tests/test_aic.c tests/test_pid.c tests/test_kin.c \
    tests/test_coord.c tests/test_frame.c tests/test_sup.c
HDRS := $(wildcard include/caic/*.h) $(wildcard tests/*.h)
WARN := -std=c99 -Wall -Wextra -Werror -Wconversion -Wshadow -Wpedantic
CPPFLAGS := -Iinclude
LDLIBS := -lm

ARM_CC := arm-none-eabi-gcc
ARM_SIZE := arm-none-eabi-size
ARM_FLAGS := -mcpu=cortex-m4 -mthumb -mfpu=fpv4-sp-d16 -mfloat-abi=hard -DCAIC_REAL_FLOAT
QEMU := qemu-system-arm
QEMU_TIMEOUT ?= 120

.PHONY: all law-eval test test-double test-float test-sanitize test-fast-math cross bench clean
all: test

$(BUILD)/double/tests: $(SRC) $(TESTS) $(HDRS)
	@mkdir -p $(@D)
	$(CC) $(WARN) -O2 -DCTEST_TRAP_FP $(CPPFLAGS) -o $@ $(SRC) $(TESTS) $(LDLIBS)

$(BUILD)/float/tests: $(SRC) $(TESTS) $(HDRS)
	@mkdir -p $(@D)
	$(CC) $(WARN) -Wdouble-promotion -DCAIC_REAL_FLOAT -O2 $(CPPFLAGS) -o $@ $(SRC) $(TESTS) $(LDLIBS)

$(BUILD)/sanitize/tests: $(SRC) $(TESTS) $(HDRS)
	@mkdir -p $(@D)
	$(CC) $(WARN) -O1 -g -fno-omit-frame-pointer -fsanitize=address,undefined,float-divide-by-zero \
	    -fno-sanitize-recover=all $(CPPFLAGS) -o $@ $(SRC) $(TESTS) $(LDLIBS)

# the law evaluator the Python agreement tests drive, in both precisions
$(BUILD)/%/law_eval: $(SRC) tests/law_eval.c $(HDRS)
	@mkdir -p $(@D)
	$(CC) $(WARN) $(if $(filter float,$*),-Wdouble-promotion -DCAIC_REAL_FLOAT) -O2 $(CPPFLAGS) -o $@ \
	    $(SRC) tests/law_eval.c $(LDLIBS)
law-eval: $(BUILD)/double/law_eval $(BUILD)/float/law_eval

test-double: $(BUILD)/double/tests
	@echo "== C tests, double build"; ./$<
test-float: $(BUILD)/float/tests
	@echo "== C tests, float build"; ./$<
test-sanitize: $(BUILD)/sanitize/tests
	@echo "== C tests, sanitizer build"; ASAN_OPTIONS=detect_leaks=1:abort_on_error=1 UBSAN_OPTIONS=halt_on_error=1 ./$<
# the core refuses -ffast-math (its NaN checks would be optimised away): the build must fail
test-fast-math:
	@echo "== -ffast-math is refused"; \
	if $(CC) -std=c99 -ffast-math $(CPPFLAGS) -fsyntax-only src/caic_aic.c 2>&1 | grep -q "needs IEEE"; \
	    then echo "ok   refused with its reason"; else echo "FAIL: not refused as designed"; exit 1; fi
test: test-double test-float test-sanitize test-fast-math

# --- Cortex-M4F: the core objects (sizes, stack) and the same tests under qemu -------------------
ARM_OBJ := $(patsubst src/%.c,$(BUILD)/arm/%.o,$(SRC))
$(BUILD)/arm/%.o: src/%.c $(HDRS)
	@mkdir -p $(@D)
	$(ARM_CC) $(WARN) -Wdouble-promotion $(ARM_FLAGS) -O2 -ffunction-sections -fstack-usage $(CPPFLAGS) -c -o $@ $<

$(BUILD)/arm/tests.elf: $(ARM_OBJ) $(TESTS) arm/startup.c arm/mps2.ld $(HDRS)
	$(ARM_CC) $(WARN) -Wdouble-promotion $(ARM_FLAGS) -O2 $(CPPFLAGS) --specs=rdimon.specs -T arm/mps2.ld \
	    -o $@ arm/startup.c $(TESTS) $(ARM_OBJ) -lm

cross: $(BUILD)/arm/tests.elf
	@echo "== Cortex-M4F core size (arm-none-eabi-size, bytes)"
	@$(ARM_SIZE) -t $(ARM_OBJ)
	@echo "== Cortex-M4F worst stack use per function (-fstack-usage, bytes)"
	@cat $(BUILD)/arm/*.su | sort -t'	' -k2 -n -r | head -n 5
	@echo "== C tests on qemu-system-arm -M mps2-an386 (float build)"
	timeout $(QEMU_TIMEOUT) $(QEMU) -M mps2-an386 -cpu cortex-m4 -nographic -monitor none -serial none \
	    -semihosting-config enable=on,target=native -kernel $(BUILD)/arm/tests.elf

# --- benchmark: the optimisation level CPython builds its extensions with (so the Python binding) ---
BENCH_OPT ?= -O3
# --------------------------------------------------------------------------------------
$(BUILD)/bench/bench_core: $(SRC) bench/bench_core.c $(HDRS)
	@mkdir -p $(@D)
	$(CC) $(WARN) $(BENCH_OPT) $(CPPFLAGS) -o $@ $(SRC) bench/bench_core.c $(LDLIBS)
bench: $(BUILD)/bench/bench_core
	./$<

clean:
	rm -rf $(BUILD)
