# caic: the README's two commands.
#   make demo   set up .venv, install, run the Section V simulation, the tension-based CAIC
#               experiment of Section VI on the MuJoCo rig, and the same through the full stack
#               (emulated CiA 402 drives on an in-process CAN bus), results in out/
#   make test   set up .venv and the cross tools, C tests (double with floating-point traps,
#               float, sanitizers), the Cortex-M4F cross build under qemu, 60 s of libFuzzer on
#               the core, and pytest
#   make fuzz   the libFuzzer targets for 5 min each, their finds merged into csrc/fuzz/corpus
#   make bench  the cycle, rig, link and study benchmarks (bench/results/cycle.json, rig.json,
#               link.json, study.json)
PYTHON ?= python3
VENV := .venv
VPY := $(VENV)/bin/python
STAMP := $(VENV)/.installed
CORE := $(wildcard csrc/src/*.c csrc/include/caic/*.h firmware_sim/csrc/*.c firmware_sim/csrc/*.h firmware_sim/_build*.py)
APT_PACKAGES := gcc-arm-none-eabi libnewlib-arm-none-eabi qemu-system-arm clang libclang-rt-dev llvm
SUDO := $(shell [ "$$(id -u)" = 0 ] || echo sudo)

.PHONY: demo test bench venv tools c-test cross fuzz-smoke fuzz pytest clean

venv: $(STAMP)
$(STAMP): pyproject.toml setup.py caic/_build.py $(CORE)
	@test -x $(VPY) || $(PYTHON) -m venv $(VENV)
	$(VPY) -m pip install --quiet --disable-pip-version-check -e '.[test,cluster]'
	@touch $@

# Debian's Cortex-M toolchain, newlib and qemu, and clang with its fuzzer runtime and llvm-cov,
# installed once when missing
tools:
	@if command -v arm-none-eabi-gcc >/dev/null && command -v qemu-system-arm >/dev/null \
	    && dpkg -s libnewlib-arm-none-eabi libclang-rt-dev >/dev/null 2>&1 && command -v clang >/dev/null \
	    && command -v llvm-cov >/dev/null; then :; else \
	    echo "installing $(APT_PACKAGES)"; \
	    $(SUDO) apt-get update -qq && DEBIAN_FRONTEND=noninteractive $(SUDO) apt-get install -y -qq \
	        --no-install-recommends $(APT_PACKAGES) >/dev/null; fi

demo: $(STAMP)
	$(VENV)/bin/caic sim section5 --out out/section5
	$(VENV)/bin/caic sim rig --mode tension --out out/rig-tension
	$(VENV)/bin/caic run --lockstep --out out/run-tension --can-log out/run-tension/can.asc

c-test:
	$(MAKE) -C csrc test
cross: tools
	$(MAKE) -C csrc cross
fuzz-smoke: tools
	$(MAKE) -C csrc fuzz-smoke
fuzz: tools
	$(MAKE) -C csrc fuzz
pytest: $(STAMP)
	$(VPY) -m pytest
test: c-test cross fuzz-smoke pytest

bench: $(STAMP)
	$(VPY) bench/bench_cycle.py
	$(VPY) bench/bench_rig.py
	$(VPY) bench/bench_link.py
	$(VPY) bench/bench_study.py

clean:
	rm -rf $(VENV) csrc/build build out bench/results *.egg-info caic/_caic*.so
