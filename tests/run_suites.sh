#!/usr/bin/env bash
# Runs every cmocka suite given as an argument (and the no-heap and include checks), reads cmocka's
# summary from stderr, and ends with one line: "N passed, N failed".
set -u
passed=0; failed=0; logdir=${BUILD:-build}/test-logs
mkdir -p "$logdir"
for check in check-nomalloc check-includes; do
    if make --no-print-directory -s $check >"$logdir/$check.log" 2>&1; then
        passed=$((passed + 1)); echo "suite $check: 1 passed"
    else
        failed=$((failed + 1)); echo "suite $check: FAILED"; cat "$logdir/$check.log"
    fi
done
for bin in "$@"; do
    name=$(basename "$bin")
    log="$logdir/$name.log"
    if [ ! -x "$bin" ]; then
        echo "suite $name: not built"; failed=$((failed + 1)); continue
    fi
    timeout 600 "$bin" >"$log.out" 2>"$log"; rc=$?
    p=$(sed -n 's/^\[  PASSED  \] \([0-9]*\) test(s)\./\1/p' "$log" | awk '{s+=$1} END {print s+0}')
    f=$(sed -n 's/^\[  FAILED  \] \([0-9]*\) test(s), listed below:/\1/p' "$log" | awk '{s+=$1} END {print s+0}')
    ran=$(grep -c '^\[ RUN      \]' "$log")
    # a crash or a suite that ended without a summary counts the tests it did not finish as failed
    if [ "$rc" -ne 0 ] && [ "$f" -eq 0 ]; then f=$(( ran > p ? ran - p : 1 )); fi
    passed=$((passed + p)); failed=$((failed + f))
    if [ "$f" -gt 0 ]; then
        echo "suite $name: $p passed, $f failed (exit $rc)"; grep -E '^\[  (FAILED|ERROR) |Failure|error:' "$log" | head -20
    else
        sk=$(sed -n 's/^\[  SKIPPED \] \([0-9]*\) test(s), listed below:/\1/p' "$log" | awk '{s+=$1} END {print s+0}')
        if [ "$sk" -gt 0 ]; then
            echo "suite $name: $p passed, $sk not run here (the suite says why: $log)"
        else
            echo "suite $name: $p passed"
        fi
    fi
done
echo "$passed passed, $failed failed"
[ "$failed" -eq 0 ]
