#!/usr/bin/env bash
# Runs every cmocka suite given as an argument (and the no-heap and include checks), JOBS at a time
# (default: nproc), reads cmocka's summary from each suite's stderr, prints a suite's line when it
# finishes, and ends with one line: "N passed, N failed" (exit 1 if any failed).
#   JOBS=N        suites at once (1: one after another)
#   TEST_FILTER   cmocka's test filter for every suite (tests/cmocka_env.c), e.g. 'test_hg*'
#   TEST_APART    suite names never run beside each other (each still runs beside the rest; why:
#                 tests/tests.mk)
# Logs per suite in $BUILD/test-logs: NAME.log (stderr: cmocka's summary and failures), NAME.log.out
# (stdout: each test's RUN and OK lines, its messages), NAME.time (its last wall time in ms, kept
# from unfiltered runs: the next run starts the longest suites first).
set -u
suite_timeout=${SUITE_TIMEOUT:-600} # seconds a suite may take (cross_test.sh: more under qemu)
passed=0; failed=0; logdir=${BUILD:-build}/test-logs
jobs=${JOBS:-$(nproc 2>/dev/null || echo 1)}
case $jobs in '' | *[!0-9]* | 0) echo "run_suites.sh: JOBS='$jobs', expected a count >= 1" >&2; exit 2 ;; esac
mkdir -p "$logdir"
now_ms() { local t=${EPOCHREALTIME/[.,]/}; echo $((t / 1000)); }
t_all=$(now_ms)

# One entry per job: "check:NAME" (a make target) or "suite:PATH" (a cmocka binary).
entries=(check:check-nomalloc check:check-includes)
for bin in "$@"; do entries+=("suite:$bin"); done
# Longest first by the last run's time (unknown ones first, in the order given): the last suite
# to start is a short one, so the cores finish together.
order=()
while read -r _ e; do order+=("$e"); done < <(
    i=0
    for e in "${entries[@]}"; do
        f="$logdir/$(basename "${e#*:}").time"
        t=$(cat "$f" 2>/dev/null); case $t in '' | *[!0-9]*) t=999999999 ;; esac
        printf '%d %06d %s\n' "$t" "$i" "$e"; i=$((i + 1))
    done | sort -k1,1nr -k2,2n | cut -d' ' -f2-)

declare -A job_entry=() job_start=()
# Ctrl-C or a kill: stop the suites still running (timeout passes the signal on to its suite).
trap 'kill -TERM "${!job_entry[@]}" 2>/dev/null; wait; echo "run_suites.sh: interrupted" >&2; exit 130' INT TERM

start() {
    local e=$1 name
    name=$(basename "${e#*:}")
    case $e in
    check:*) timeout "$suite_timeout" make --no-print-directory -s "$name" >"$logdir/$name.log" 2>&1 & ;;
    suite:*)
        if [ ! -x "${e#suite:}" ]; then
            echo "suite $name: not built"; failed=$((failed + 1)); return
        fi
        timeout "$suite_timeout" "${e#suite:}" >"$logdir/$name.log.out" 2>"$logdir/$name.log" & ;;
    esac
    job_entry[$!]=$e; job_start[$!]=$(now_ms)
}

# The line (and on failure the reasons) of the job that ended: pid $1, exit status $2.
finish() {
    local pid=$1 rc=$2 e=${job_entry[$1]} name log ms p f ran sk why=
    name=$(basename "${e#*:}"); log="$logdir/$name.log"
    ms=$(($(now_ms) - job_start[$pid]))
    unset "job_entry[$pid]" "job_start[$pid]"
    [ -n "${TEST_FILTER:-}" ] || echo "$ms" >"$logdir/$name.time"
    local took="$((ms / 1000)).$((ms % 1000 / 100)) s"
    [ "$rc" = 124 ] && why=", timed out after $suite_timeout s"
    [ "$rc" -gt 128 ] && why=", killed by SIG$(kill -l $((rc - 128)) 2>/dev/null)"
    if [ "${e%%:*}" = check ]; then
        if [ "$rc" = 0 ]; then
            passed=$((passed + 1)); echo "suite $name: 1 passed ($took)"
        else
            failed=$((failed + 1)); echo "suite $name: FAILED (exit $rc$why)"; cat "$log"
        fi
        return
    fi
    p=$(sed -n 's/^\[  PASSED  \] \([0-9]*\) test(s)\./\1/p' "$log" | awk '{s+=$1} END {print s+0}')
    f=$(sed -n 's/^\[  FAILED  \] \([0-9]*\) test(s), listed below:/\1/p' "$log" | awk '{s+=$1} END {print s+0}')
    ran=$(cat "$log" "$log.out" | grep -c '^\[ RUN      \]')   # cmocka: RUN and OK on stdout
    # a crash or a suite that ended without a summary counts the tests it did not finish as failed
    if [ "$rc" -ne 0 ] && [ "$f" -eq 0 ]; then
        [ "$p" -eq 0 ] && p=$(cat "$log" "$log.out" | grep -c '^\[       OK \]')
        f=$(( ran > p ? ran - p : 1 ))
    fi
    passed=$((passed + p)); failed=$((failed + f))
    if [ "$f" -gt 0 ]; then
        echo "suite $name: $p passed, $f failed (exit $rc$why, $took)"
        grep -E '^\[  (FAILED|ERROR) |Failure|error:' "$log" | head -20
    else
        sk=$(sed -n 's/^\[  SKIPPED \] \([0-9]*\) test(s), listed below:/\1/p' "$log" | awk '{s+=$1} END {print s+0}')
        if [ "$sk" -gt 0 ]; then
            echo "suite $name: $p passed, $sk not run here (the suite says why: $log) ($took)"
        else
            echo "suite $name: $p passed ($took)"
        fi
    fi
}

reap() {
    local pid= rc e
    wait -n -p pid; rc=$?
    if [ -n "$pid" ]; then finish "$pid" "$rc"; return; fi
    # no job left to wait for, though some were not reaped: count them failed rather than loop
    for e in "${job_entry[@]}"; do echo "suite $(basename "${e#*:}"): lost (wait: exit $rc)"; failed=$((failed + 1)); done
    job_entry=()
}

apart() { case " ${TEST_APART:-} " in *" $(basename "${1#*:}") "*) return 0 ;; esac; return 1; }
apart_running() {
    local p
    for p in "${!job_entry[@]}"; do apart "${job_entry[$p]}" && return 0; done
    return 1
}
# the first suite in `order` that may start now: with one of TEST_APART running, none of the others
pending=("${order[@]}")
while [ "${#pending[@]}" -gt 0 ]; do
    while [ "${#job_entry[@]}" -ge "$jobs" ]; do reap; done
    next=-1
    for i in "${!pending[@]}"; do
        if ! apart "${pending[$i]}" || ! apart_running; then next=$i; break; fi
    done
    if [ "$next" -lt 0 ]; then reap; continue; fi
    start "${pending[$next]}"
    unset "pending[$next]"; pending=("${pending[@]}")
done
while [ "${#job_entry[@]}" -gt 0 ]; do reap; done

echo "tests: ${#order[@]} suites in $((($(now_ms) - t_all) / 1000)) s, $jobs at a time (JOBS)"
echo "$passed passed, $failed failed"
[ "$failed" -eq 0 ]
