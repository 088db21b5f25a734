#!/usr/bin/env bash
# make fuzz-coverage: runs each harness of FUZZ_BUILD (built with clang's source coverage) once
# over its inputs (tests/fuzz/corpus, tests/fuzz/regressions and what `make fuzz` kept in
# build-fuzz/corpus) and prints the line and branch coverage llvm-cov reports for the source
# files that read those bytes.
set -u
build=${FUZZ_BUILD:-build-fuzzcov}
declare -A files=(
    [pgm]="firmware/pgm.c" [replay_pgm]="hal/replay/replay_pgm.c" [png]="hal/replay/replay_png.c"
    [board]="firmware/board.c" [scene]="hal/sim/sim_scene.c" [reference]="firmware/reference_file.c"
    [replay_index]="hal/replay/replay_camera.c" [modbus_tcp]="proto/mb_server.c proto/mb_validate.c"
    [modbus_rtu]="proto/mb_server.c proto/mb_validate.c" [lc_unpack]="hal/libcamera/lc_unpack.c")
llvm_cov=$(command -v llvm-cov || command -v llvm-cov-14); profdata=$(command -v llvm-profdata || command -v llvm-profdata-14)
[ -n "$llvm_cov" ] && [ -n "$profdata" ] || { echo "coverage.sh: llvm-cov and llvm-profdata are needed (apt-get install llvm)"; exit 1; }
mkdir -p "$build/coverage"
printf '%-13s %-28s %6s %10s %10s\n' harness file inputs lines branches
for t in "$@"; do
    bin=$build/fuzz/fuzz_$t
    dirs=()
    for d in tests/fuzz/corpus/"$t" tests/fuzz/regressions/"$t" build-fuzz/corpus/"$t"; do
        [ -d "$d" ] && dirs+=("$d")
    done
    inputs=$(find "${dirs[@]}" -type f | wc -l)
    prof=$build/coverage/$t
    tmp=$(mktemp -d -p /dev/shm 2>/dev/null || mktemp -d)
    # -runs=0: each input once, nothing new tried
    TMPDIR=$tmp LLVM_PROFILE_FILE="$prof.profraw" ASAN_OPTIONS=detect_leaks=0 "$bin" -runs=0 "${dirs[@]}" \
        >"$prof.log" 2>&1 || { echo "$t: the replay failed ($prof.log)"; rm -rf "$tmp"; continue; }
    rm -rf "$tmp"
    "$profdata" merge -sparse "$prof.profraw" -o "$prof.profdata"
    for f in ${files[$t]}; do
        # llvm-cov report's columns: regions, missed, cover, functions, missed, executed, lines, missed, cover, branches, missed, cover
        line=$("$llvm_cov" report "$bin" -instr-profile="$prof.profdata" "$f" | grep -E "^(/.*)?$f " | head -1)
        read -r -a c <<<"$line"
        printf '%-13s %-28s %6s %10s %10s\n' "$t" "$f" "$inputs" "${c[9]:-?}" "${c[12]:-?}"
    done
done
