#!/bin/sh
# Runs one libFuzzer target for a fixed time on its corpus, then measures what the corpus covers
# of the code under test (source-based coverage, llvm-cov), and prints one line.
#   run.sh FUZZ_BIN COV_BIN ALLOW_FILE CORPUS_DIR WORK_DIR SECONDS
# FUZZ_BIN is the sanitized fuzzer, COV_BIN the same harness built for coverage, ALLOW_FILE names
# the code under test (its src: lines). New inputs go to WORK_DIR: the repository's corpus is only
# read (`make fuzz` merges into it). Exits non-zero on a crash, a sanitizer report or a broken
# invariant; the input is then kept beside WORK_DIR as <target>-crash-*, the output in WORK_DIR.log.
set -u
bin=$1 covbin=$2 allow=$3 corpus=$4 work=$5 secs=$6
name=$(basename "$bin")
mkdir -p "$work"
log="$work.log"
"$bin" -max_total_time="$secs" -print_final_stats=1 -artifact_prefix="$(dirname "$work")/$name-" \
    "$work" "$corpus" >"$log" 2>&1
rc=$?
runs=$(sed -n 's/^stat::number_of_executed_units: *//p' "$log")
if [ "$rc" -ne 0 ]; then
    echo "$name: FAILED (exit $rc) after ${runs:-?} executions, see $log"
    grep -E 'invariant broken|ERROR|SUMMARY|runtime error' "$log" | head -n 5
    exit "$rc"
fi
# what the corpus (the repository's and this run's) covers of the code under test
files=$(sed -n 's|^src:\*\(.*\)$|src/\1|p' "$allow")
prof="$work.profraw"
LLVM_PROFILE_FILE="$prof" "$covbin" -runs=0 "$work" "$corpus" >/dev/null 2>&1
llvm-profdata merge -sparse "$prof" -o "$work.profdata"
# TOTAL: regions, missed, %, functions, missed, %, lines, missed, %, branches, missed, %
set -- $(llvm-cov report "$covbin" -instr-profile="$work.profdata" $files | sed -n 's/^TOTAL *//p')
echo "$name: ${runs:-?} executions in $secs s, 0 crashes; the corpus covers ${9} of the lines, ${12} of the branches of $(echo $files | sed 's|src/||g')"
