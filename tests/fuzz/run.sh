#!/usr/bin/env bash
# Runs each libFuzzer harness named as an argument for FUZZ_SECONDS seconds (make fuzz builds
# them in FUZZ_BUILD), starting from its committed seeds (tests/fuzz/corpus/NAME) and regression
# inputs (tests/fuzz/regressions/NAME) plus what earlier runs found (FUZZ_BUILD/corpus/NAME).
# Prints one line per harness: executions, executions per second, edges covered (libFuzzer's
# "cov"), features, the corpus it ended with; a crash, leak or timeout leaves its input in
# FUZZ_BUILD/crashes/ and fails the run (copy it to tests/fuzz/regressions/NAME/ once fixed).
# The last line: "fuzz: N harnesses, N failed".
set -u
build=${FUZZ_BUILD:-build-fuzz}; secs=${FUZZ_SECONDS:-60}
case $secs in '' | *[!0-9]* | 0) echo "run.sh: FUZZ_SECONDS='$secs', expected whole seconds >= 1" >&2; exit 2 ;; esac
mkdir -p "$build/crashes" "$build/fuzz-logs"
failed=0; n=0
printf '%-14s %12s %9s %7s %7s %9s\n' harness executions exec/s cov ft corpus
for t in "$@"; do
    bin=$build/fuzz/fuzz_$t; log=$build/fuzz-logs/$t.log; work=$build/corpus/$t
    n=$((n + 1))
    if [ ! -x "$bin" ]; then echo "$t: $bin not built"; failed=$((failed + 1)); continue; fi
    mkdir -p "$work"
    seeds=(tests/fuzz/corpus/"$t")
    [ -d tests/fuzz/regressions/"$t" ] && seeds+=(tests/fuzz/regressions/"$t")
    # the harnesses write their files under TMPDIR; each run its own, in memory where there is
    # /dev/shm (30 times the executions of a disk-backed /tmp here)
    tmp=$(mktemp -d -p /dev/shm 2>/dev/null || mktemp -d); rc=0
    TMPDIR=$tmp ASAN_OPTIONS=${ASAN_OPTIONS:-detect_leaks=1} "$bin" -max_total_time="$secs" \
        -timeout=10 -rss_limit_mb=2048 -max_len=65536 -print_final_stats=1 \
        -artifact_prefix="$build/crashes/$t-" "$work" "${seeds[@]}" >"$log" 2>&1 || rc=$?
    rm -rf "$tmp"
    execs=$(sed -n 's/^stat::number_of_executed_units: *//p' "$log" | tail -1)
    speed=$(sed -n 's/^stat::average_exec_per_sec: *//p' "$log" | tail -1)
    last=$(grep -E '^#[0-9]+' "$log" | tail -1)
    cov=$(sed -n 's/.* cov: \([0-9]*\).*/\1/p' <<<"$last"); ft=$(sed -n 's/.* ft: \([0-9]*\).*/\1/p' <<<"$last")
    corp=$(sed -n 's/.* corp: \([0-9]*\/[0-9]*[a-zA-Z]*\).*/\1/p' <<<"$last")
    printf '%-14s %12s %9s %7s %7s %9s\n' "$t" "${execs:-?}" "${speed:-?}" "${cov:-?}" "${ft:-?}" "${corp:-?}"
    if [ "$rc" -ne 0 ]; then
        failed=$((failed + 1))
        echo "$t: FAILED (exit $rc); $log:"
        grep -E 'ERROR|SUMMARY|fuzz: |Test unit written|==[0-9]+==' "$log" | head -20
    fi
done
echo "fuzz: $n harnesses, $failed failed ($secs s each)"
[ "$failed" -eq 0 ]
