# The caic core: builds and tests with make alone, no Python.
#   make test    C unit tests: double (floating-point exceptions trapped), float, and sanitizer
#                (address, undefined, float-divide-by-zero)
#   make cross   Cortex-M4F float build, size and stack figures, tests on an emulated mps2-an386,
#                instructions per cycle of the supervisor and the coordinator there (m4f-count),
#                the worst stack of caic_ctl_step's call tree (m4f-stack)
#   make pil     processor in the loop: the whole controller behind a serial link, on the emulated
#                Cortex-M4F (build/arm/pil.elf) and as the host's float build (build/float/pil_host),
#                each also with sinf/cosf through double (*_trig); caic/pil.py runs them
#   make bench   the per-actuator-step timing of the core, -O3 (bench/bench_cycle.py runs it)
#   make fuzz-smoke  each libFuzzer target (clang, address + undefined sanitizers) for FUZZ_SMOKE_S
#                seconds on the repository's corpus: 15 s each, 90 s in all (make test runs it)
#   make fuzz    each target for FUZZ_S seconds (300), then merges what it found into fuzz/corpus/
CC ?= cc
BUILD ?= build
SRC := src/caic_aic.c src/caic_pid.c src/caic_kin.c src/caic_coord.c src/caic_frame.c src/caic_sup.c src/caic_status.c src/caic_ctl.c
TESTS := tests/test_main.c tests/ctest.c tests/test_aic.c tests/test_pid.c tests/test_kin.c \
    tests/test_coord.c tests/test_frame.c tests/test_sup.c tests/test_ctl.c
HDRS := $(wildcard include/caic/*.h) $(wildcard tests/*.h)
WARN := -std=c99 -Wall -Wextra -Werror -Wconversion -Wshadow -Wpedantic
CPPFLAGS := -Iinclude
LDLIBS := -lm

ARM_CC := arm-none-eabi-gcc
ARM_SIZE := arm-none-eabi-size
ARM_FLAGS := -mcpu=cortex-m4 -mthumb -mfpu=fpv4-sp-d16 -mfloat-abi=hard -DCAIC_REAL_FLOAT
QEMU := qemu-system-arm
QEMU_TIMEOUT ?= 120

.PHONY: all law-eval test test-double test-float test-sanitize test-fast-math cross bench clean \
    fuzz fuzz-smoke m4f-count m4f-stack m4f-profile pil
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
# the optimisation per object (ARM_OPT_<name> overrides ARM_OPT), chosen by instructions per
# caic_ctl_step at 30 cables (make m4f-count) against flash (arm-none-eabi-size -t of the objects):
#   every object -O2: 69,388, 29,073 B;  -O2 -fno-math-errno: 68,936, 28,765 B;
#   these (-O3 for kin, aic, coord, sup): 64,713, 34,169 B;  every object -O3: 64,301, 38,009 B;
#   every object -Os: 81,173, 22,848 B.
# -O3 unrolls and specialises the kinematics' and the laws' loops; -fno-math-errno lets sqrtf be
# the one VSQRT instruction without its errno branch (the same correctly rounded root). Neither
# changes a result: no contraction (-std=c99), no reassociation, no vector unit for floats.
ARM_OPT ?= -O2 -fno-math-errno
ARM_OPT_caic_kin ?= -O3 -fno-math-errno
ARM_OPT_caic_aic ?= -O3 -fno-math-errno
ARM_OPT_caic_coord ?= -O3 -fno-math-errno
ARM_OPT_caic_sup ?= -O3 -fno-math-errno
$(BUILD)/arm/%.o: src/%.c $(HDRS)
	@mkdir -p $(@D)
	$(ARM_CC) $(WARN) -Wdouble-promotion $(ARM_FLAGS) $(or $(ARM_OPT_$*),$(ARM_OPT)) -ffunction-sections -fstack-usage -fcallgraph-info=su $(CPPFLAGS) -c -o $@ $<

$(BUILD)/arm/tests.elf: $(ARM_OBJ) $(TESTS) arm/startup.c arm/mps2.ld $(HDRS)
	$(ARM_CC) $(WARN) -Wdouble-promotion $(ARM_FLAGS) -O2 $(CPPFLAGS) --specs=rdimon.specs -T arm/mps2.ld \
	    -o $@ arm/startup.c $(TESTS) $(ARM_OBJ) -lm

$(BUILD)/arm/bench_m4f.elf: $(ARM_OBJ) bench/bench_m4f.c bench/scenario.h bench/scenario_ctl.h arm/startup.c arm/systick.h arm/mps2.ld $(HDRS)
	$(ARM_CC) $(WARN) -Wdouble-promotion $(ARM_FLAGS) -O2 $(CPPFLAGS) --specs=rdimon.specs -T arm/mps2.ld \
	    -o $@ arm/startup.c bench/bench_m4f.c $(ARM_OBJ) -lm
# instructions per cycle on the M4F: qemu -icount makes guest time count instructions
m4f-count: $(BUILD)/arm/bench_m4f.elf
	@echo "== Cortex-M4F instructions per cycle (qemu-system-arm -icount shift=0, float build, -O2)"
	@timeout $(QEMU_TIMEOUT) $(QEMU) -M mps2-an386 -cpu cortex-m4 -icount shift=0 -nographic -monitor none \
	    -serial none -semihosting-config enable=on,target=native -kernel $<
# the worst stack of the whole controller's step: each function's frame (-fstack-usage) summed along
# the call graph (-fcallgraph-info=su, GCC 10+); the library functions it reaches (libm, memcpy)
# from the linked ELF's disassembly. bench_m4f.c's painted stack is checked against it.
PYTHON ?= python3
ARM_OBJDUMP := arm-none-eabi-objdump
m4f-stack: $(BUILD)/arm/bench_m4f.elf
	@$(PYTHON) bench/stack_tree.py --root caic_ctl_step --elf $< --objdump $(ARM_OBJDUMP) $(ARM_OBJ:.o=.ci)

# where the step's instructions go: a function-level profile of caic_ctl_step's scenario at
# PROF_M cables (bench/prof_m4f.c under qemu -singlestep -d exec, bench/m4f_profile.py)
# (PROF_SETUP: the scenario's setup, ctl_setup or ctl_setup_full, ctl_setup_shipped, ctl_setup_shipped_ff)
PROF_M ?= 30
PROF_SETUP ?= ctl_setup
$(BUILD)/arm/prof_m4f_$(PROF_SETUP)_$(PROF_M).elf: $(ARM_OBJ) bench/prof_m4f.c bench/scenario_ctl.h arm/startup.c arm/mps2.ld $(HDRS)
	$(ARM_CC) $(WARN) -Wno-unused-function -Wdouble-promotion $(ARM_FLAGS) -O2 -DPROF_M=$(PROF_M) \
	    -DPROF_SETUP=$(PROF_SETUP) $(CPPFLAGS) --specs=rdimon.specs -T arm/mps2.ld -o $@ arm/startup.c \
	    bench/prof_m4f.c $(ARM_OBJ) -lm
m4f-profile: $(BUILD)/arm/prof_m4f_$(PROF_SETUP)_$(PROF_M).elf
	@$(PYTHON) bench/m4f_profile.py --elf $< --qemu $(QEMU) --nm $(ARM_CC:gcc=nm)

cross: $(BUILD)/arm/tests.elf $(BUILD)/arm/bench_m4f.elf $(BUILD)/arm/pil.elf $(BUILD)/arm/pil_trig.elf
	@echo "== Cortex-M4F core size (arm-none-eabi-size, bytes)"
	@$(ARM_SIZE) -t $(ARM_OBJ)
	@echo "== Cortex-M4F worst stack use per function (-fstack-usage, bytes)"
	@cat $(BUILD)/arm/*.su | sort -t'	' -k2 -n -r | head -n 5
	@echo "== C tests on qemu-system-arm -M mps2-an386 (float build)"
	timeout $(QEMU_TIMEOUT) $(QEMU) -M mps2-an386 -cpu cortex-m4 -nographic -monitor none -serial none \
	    -semihosting-config enable=on,target=native -kernel $(BUILD)/arm/tests.elf
	@$(MAKE) --no-print-directory m4f-count
	@echo "== Cortex-M4F worst stack of caic_ctl_step's call tree (bytes)"
	@$(MAKE) --no-print-directory m4f-stack

# --- processor in the loop (pil/caic_pil.h): the whole controller behind a serial link, on the
# emulated Cortex-M4F (build/arm/pil.elf, the CMSDK UART0 as qemu's -serial) and, as the reference
# it is compared with, the host's float build of the same code (build/float/pil_host, stdin and
# stdout); caic/pil.py runs either. -std=c99 (WARN) keeps both builds from contracting a * b + c
# into a fused multiply-add (GCC's -ffp-contract=off in ISO C modes): stated here, not relied on.
PIL_SRC := pil/caic_pil.c
PIL_HDRS := pil/caic_pil.h
$(BUILD)/arm/pil.elf: $(ARM_OBJ) $(PIL_SRC) arm/pil_main.c arm/startup.c arm/systick.h arm/mps2.ld $(HDRS) $(PIL_HDRS)
	$(ARM_CC) $(WARN) -Wdouble-promotion $(ARM_FLAGS) -O2 -ffp-contract=off $(CPPFLAGS) -Ipil \
	    --specs=rdimon.specs -T arm/mps2.ld -o $@ arm/startup.c arm/pil_main.c $(PIL_SRC) $(ARM_OBJ) -lm
$(BUILD)/float/pil_host: $(SRC) $(PIL_SRC) pil/pil_host.c $(HDRS) $(PIL_HDRS)
	@mkdir -p $(@D)
	$(CC) $(WARN) -Wdouble-promotion -DCAIC_REAL_FLOAT -O2 -ffp-contract=off $(CPPFLAGS) -Ipil -o $@ \
	    $(SRC) $(PIL_SRC) pil/pil_host.c $(LDLIBS)
# the same two with sinf and cosf through the double functions, rounded once (pil/pil_trig.c): the
# experiment that names what the float builds' disagreement comes from (tests/test_pil.py)
PIL_TRIG := -include pil/pil_trig.h
$(BUILD)/arm/pil_trig.elf: $(SRC) $(PIL_SRC) pil/pil_trig.c pil/pil_trig.h arm/pil_main.c arm/startup.c arm/mps2.ld $(HDRS) $(PIL_HDRS)
	$(ARM_CC) $(WARN) -Wdouble-promotion $(ARM_FLAGS) -O2 -ffp-contract=off $(PIL_TRIG) $(CPPFLAGS) -Ipil \
	    --specs=rdimon.specs -T arm/mps2.ld -o $@ arm/startup.c arm/pil_main.c $(PIL_SRC) pil/pil_trig.c $(SRC) -lm
$(BUILD)/float/pil_host_trig: $(SRC) $(PIL_SRC) pil/pil_trig.c pil/pil_trig.h pil/pil_host.c $(HDRS) $(PIL_HDRS)
	@mkdir -p $(@D)
	$(CC) $(WARN) -Wdouble-promotion -DCAIC_REAL_FLOAT -O2 -ffp-contract=off $(PIL_TRIG) $(CPPFLAGS) -Ipil -o $@ \
	    $(SRC) $(PIL_SRC) pil/pil_trig.c pil/pil_host.c $(LDLIBS)
pil: $(BUILD)/arm/pil.elf $(BUILD)/float/pil_host $(BUILD)/arm/pil_trig.elf $(BUILD)/float/pil_host_trig

# --- benchmark: the optimisation level CPython builds its extensions with (so the Python binding) ---
BENCH_OPT ?= -O3
# --------------------------------------------------------------------------------------
$(BUILD)/bench/bench_core: $(SRC) bench/bench_core.c $(HDRS)
	@mkdir -p $(@D)
	$(CC) $(WARN) $(BENCH_OPT) $(CPPFLAGS) -o $@ $(SRC) bench/bench_core.c $(LDLIBS)
bench: $(BUILD)/bench/bench_core
	./$<
# the whole controller's cycle on the host, the scenario bench_m4f counts (bench/bench_cycle.py)
$(BUILD)/bench/bench_ctl_host: $(SRC) bench/bench_ctl_host.c bench/scenario_ctl.h $(HDRS)
	@mkdir -p $(@D)
	$(CC) $(WARN) $(BENCH_OPT) $(CPPFLAGS) -o $@ $(SRC) bench/bench_ctl_host.c $(LDLIBS)

# --- libFuzzer: the frame decoder, every init, the coordinator and supervisor steps, the controller
# fuzz/run.sh runs each for a while, then reports the lines and branches of the code under test
# (fuzz/<target>.allow, which also limits the fuzzer's coverage guidance to it) that the corpus
# reaches, from a second build of the harness with source-based coverage. step_float: the float build.
FUZZ_CC ?= clang
FUZZ_FLAGS := -std=c99 -g -O1 -fsanitize=fuzzer,address,undefined,float-divide-by-zero \
    -fno-sanitize-recover=all
COV_FLAGS := -std=c99 -O1 -fsanitize=fuzzer -fprofile-instr-generate -fcoverage-mapping
FUZZ_TARGETS := frame init step step_float ctl ctl_float
FUZZ_SMOKE_S ?= 15
FUZZ_S ?= 300
fuzz_src = fuzz/fuzz_$(patsubst %_float,%,$(1)).c
fuzz_def = $(if $(filter %_float,$(1)),-DCAIC_REAL_FLOAT)
fuzz_allow = fuzz/$(patsubst %_float,%,$(1)).allow
.SECONDEXPANSION:
$(BUILD)/fuzz/fuzz_%: $$(call fuzz_src,$$*) fuzz/fuzz.h $(SRC) $(HDRS) $$(call fuzz_allow,$$*)
	@mkdir -p $(@D)
	$(FUZZ_CC) $(FUZZ_FLAGS) $(call fuzz_def,$*) -fsanitize-coverage-allowlist=$(call fuzz_allow,$*) \
	    $(CPPFLAGS) -o $@ $(call fuzz_src,$*) $(SRC) -lm
$(BUILD)/fuzz/cov_%: $$(call fuzz_src,$$*) fuzz/fuzz.h $(SRC) $(HDRS)
	@mkdir -p $(@D)
	$(FUZZ_CC) $(COV_FLAGS) $(call fuzz_def,$*) $(CPPFLAGS) -o $@ $(call fuzz_src,$*) $(SRC) -lm
FUZZ_BINS := $(foreach t,$(FUZZ_TARGETS),$(BUILD)/fuzz/fuzz_$(t) $(BUILD)/fuzz/cov_$(t))
fuzz_run = sh fuzz/run.sh $(BUILD)/fuzz/fuzz_$(1) $(BUILD)/fuzz/cov_$(1) $(call fuzz_allow,$(1)) \
    fuzz/corpus/$(1) $(BUILD)/fuzz/work_$(1) $(2)
fuzz-smoke: $(FUZZ_BINS)
	@echo "== libFuzzer, $(FUZZ_SMOKE_S) s per target on fuzz/corpus (address, undefined sanitizers)"
	@rm -rf $(BUILD)/fuzz/work_*
	@rc=0; $(foreach t,$(FUZZ_TARGETS),$(call fuzz_run,$(t),$(FUZZ_SMOKE_S)) || rc=1;) exit $$rc
fuzz: $(FUZZ_BINS)
	@rc=0; $(foreach t,$(FUZZ_TARGETS),mkdir -p fuzz/corpus/$(t); \
	    $(call fuzz_run,$(t),$(FUZZ_S)) || rc=1; \
	    $(BUILD)/fuzz/fuzz_$(t) -merge=1 fuzz/corpus/$(t) $(BUILD)/fuzz/work_$(t) >/dev/null 2>&1; \
	    echo "   fuzz/corpus/$(t): $$(ls fuzz/corpus/$(t) | wc -l) inputs";) exit $$rc

clean:
	rm -rf $(BUILD)
