#!/usr/bin/env bash
# The 64-bit Arm build, tested on the build machine under qemu-user (issue 6):
#   1. installs Debian's cross toolchain, qemu-user and the arm64 -dev packages (multiarch);
#   2. builds phasecam and every suite: make BOARD=rpi5 CROSS=aarch64-linux-gnu- (-mcpu=cortex-a76,
#      hal/cross.mk) into build/aarch64-linux-gnu;
#   3. runs the suites below under qemu-aarch64 with tests/run_suites.sh (its "N passed, N failed"),
#      JOBS at a time (default: nproc);
#   4. runs the aarch64 phasecam itself: a measurement on the simulated board, whose result.csv
#      must equal the native build's byte for byte, and the Pi 5 board failing fast here.
# Usage: bash tests/cross_test.sh [--no-install] [--all]   (root or sudo for the install)
#   --all         every suite (the default leaves out four slow or timing-bound ones, below)
#   CROSS_SUITES  the suites to run, names without test_; CROSS_SKIP the ones the default leaves out
set -euo pipefail
cd "$(dirname "$0")/.."

# All in one function, so bash has read the whole script before it runs any of it.
main() {
    TRIPLET=aarch64-linux-gnu
    CROSS=$TRIPLET-
    BUILD=${CROSS_BUILD:-build/$TRIPLET}   # CROSS_BUILD: another folder for the aarch64 build
    NATIVE_BUILD=${NATIVE_BUILD:-build}     # the native build its result is compared with
    install=1 all=0
    for a in "$@"; do
        case $a in
        --no-install) install=0 ;;
        --all) all=1 ;;
        *) echo "cross_test.sh: unknown option '$a', expected --no-install or --all" >&2; exit 2 ;;
        esac
    done

    # Under emulation a suite runs 10 to 80 times slower than natively (qemu-user 7.2 on two cores:
    # all of them take about 15 minutes). By default every suite runs but five, which repeat what the
    # others cover or which emulation cannot time: alloc (the whole firmware under an allocation
    # counter, 3.5 min), knobs (accuracy against every knob over many scenes, 3.6 min), proto_server
    # and proto_clients (Modbus over sockets and ptys against host clients, with byte and idle
    # timeouts that emulation's slowness makes flaky). The pipeline (pipeline, golden_render), the
    # simulated board end to end (sim, sim_effects, recovery), the CLI, boards, PGM, registers, the
    # real backends and the installation run.
    # honesty (pulls over 80 simulated measurements, 2.5 min natively) repeats on the same code, as
    # do mie and defects (20 and 9 simulated measurements, about a minute each natively); proto_soak
    # asserts a wall-clock latency percentile that emulation cannot meet; http drives the host's
    # Chromium against the server; colour (per-channel measurements of full frames over seeds and
    # four Bayer orders, 80 s natively) ran past the suite's 600 s limit under qemu, and its binning
    # is the mono code's per channel (the mono suites run here).
    CROSS_SKIP=${CROSS_SKIP-alloc knobs honesty proto_server proto_clients proto_soak mie defects http colour}
    all_suites=$(for f in tests/test_*.c; do f=${f#tests/test_}; echo "${f%.c}"; done)
    if [ -n "${CROSS_SUITES:-}" ]; then
        SUITES=$CROSS_SUITES
    elif [ "$all" = 1 ]; then
        SUITES=$all_suites CROSS_SKIP=
    else
        SUITES=$(for s in $all_suites; do case " $CROSS_SKIP " in *" $s "*) ;; *) echo "$s" ;; esac; done)
    fi
    echo "cross_test.sh: suites under qemu: $(echo $SUITES)${CROSS_SKIP:+ (not run: $CROSS_SKIP; --all runs them)}"

    t0=$(date +%s)
    if [ "$install" = 1 ]; then
        SUDO=; [ "$(id -u)" = 0 ] || SUDO=sudo
        export DEBIAN_FRONTEND=noninteractive
        APT="$SUDO apt-get -o DPkg::Lock::Timeout=600 -y -qq"
        if ! dpkg --print-foreign-architectures | grep -qx arm64; then
            $SUDO dpkg --add-architecture arm64
        fi
        $APT update
        $APT install --no-install-recommends make pkg-config gcc-$TRIPLET g++-$TRIPLET \
            binutils-$TRIPLET qemu-user libc6:arm64 libstdc++6:arm64 libcmocka-dev:arm64 \
            libmodbus-dev:arm64 libcamera-dev:arm64 libgpiod-dev:arm64 libdrm-dev:arm64 libpng-dev:arm64 \
            libmicrohttpd-dev:arm64 \
            libraw-dev:arm64 >/dev/null
    fi
    t1=$(date +%s)

    mkdir -p "$BUILD"
    make --no-print-directory -j"$(nproc)" BOARD=rpi5 CROSS=$CROSS BUILD="$BUILD" test-build \
        $(for s in $SUITES; do echo "$BUILD/tests/test_$s"; done) >"$BUILD/build.log" 2>&1 || {
        tail -40 "$BUILD/build.log"; echo "cross_test.sh: the aarch64 build failed (whole log: $BUILD/build.log)"; exit 1; }
    machine=$($TRIPLET-readelf -h "$BUILD/phasecam" | sed -n 's/^ *Machine: *//p')
    [ "$machine" = AArch64 ] || { echo "cross_test.sh: $BUILD/phasecam is for '$machine', expected AArch64"; exit 1; }
    t2=$(date +%s)
    echo "cross_test.sh: aarch64 build in $((t2 - t1)) s (install $((t1 - t0)) s): $BUILD/phasecam, $machine, $(grep -o -- '-mcpu=[^ ]*' "$BUILD/build.log" | sort -u | tr '\n' ' ')"

    # Without binfmt_misc (containers) a foreign binary cannot be exec'd: each suite gets a wrapper
    # of its own name that runs it under qemu. The dynamic loader and libraries are the multiarch
    # ones (/lib/ld-linux-aarch64.so.1, /usr/lib/aarch64-linux-gnu), so no -L is needed.
    QEMU="qemu-$(echo $TRIPLET | cut -d- -f1)"
    wrap=$BUILD/qemu
    rm -rf "$wrap" && mkdir -p "$wrap"
    printf '#!/bin/sh\nexec %s "%s/phasecam" "$@"\n' "$QEMU" "$PWD/$BUILD" >"$wrap/phasecam"
    chmod +x "$wrap/phasecam"
    bins=()
    for s in $SUITES; do
        printf '#!/bin/sh\nexec %s "%s/tests/test_%s" "$@"\n' "$QEMU" "$PWD/$BUILD" "$s" >"$wrap/test_$s"
        chmod +x "$wrap/test_$s"
        bins+=("$wrap/test_$s")
    done

    # The suites' make calls (check-nomalloc, install) see the same cross build; the suites that
    # run the phasecam binary (PHASECAM) get its wrapper.
    set +e
    # PHASECAM_EMULATION tells a suite it runs under qemu-user: test_hw_gpiod_lines then leaves
    # out its one test that forks a threaded server (qemu-user aborts the child), and says so.
    # The suites run JOBS at a time (default: nproc), TEST_APART (tests/tests.mk) never together.
    TEST_APART=$(make -s --no-print-directory print-TEST_APART) \
    CROSS=$CROSS BOARD=rpi5 BUILD=$BUILD PHASECAM=$PWD/$wrap/phasecam PHASECAM_EMULATION=$QEMU \
        SUITE_TIMEOUT=${SUITE_TIMEOUT:-1500} bash tests/run_suites.sh "${bins[@]}" | tee "$BUILD/suites.log"
    suites_rc=${PIPESTATUS[0]}
    set -e
    t3=$(date +%s)

    # The aarch64 binary on its own: the simulated board must measure exactly what the native
    # build measures (no FMA contraction in ISO C mode, the same libm results), and the Pi 5 board
    # must fail fast on a machine with no camera.
    bin_rc=0
    scene=tests/scenes/bench_milk_hg09.scene
    out=$BUILD/run-sim
    rm -rf "$out" "$out-native"
    if ! $QEMU "$BUILD/phasecam" run --board board/sim.conf --scene $scene --out "$out" >"$out.log" 2>&1; then
        cat "$out.log"; echo "cross_test.sh: aarch64 phasecam run on the simulated board failed"; bin_rc=1
    elif [ -x "$NATIVE_BUILD/phasecam" ]; then
        "$NATIVE_BUILD/phasecam" run --board board/sim.conf --scene $scene --out "$out-native" >/dev/null 2>&1
        # each is the folder's newest result set; their first lines are their own measurement ids
        a="$out/latest/result.csv" n="$out-native/latest/result.csv"
        if cmp -s <(tail -n +2 "$a") <(tail -n +2 "$n"); then
            echo "cross_test.sh: aarch64 and native result.csv identical ($(($(wc -l <"$a") - 2)) bins)"
        else
            diff <(tail -n +2 "$a") <(tail -n +2 "$n") | head -6
            echo "cross_test.sh: aarch64 and native result.csv differ"; bin_rc=1
        fi
    fi
    if ! ls /dev/media* >/dev/null 2>&1; then
        set +e
        msg=$($QEMU "$BUILD/phasecam" run --board board/rpi5.conf 2>&1); rc=$?
        set -e
        if [ "$rc" = 1 ] && [ "$msg" = "phasecam: no camera found; libcamera sees 0 cameras" ]; then
            echo "cross_test.sh: aarch64 phasecam on board/rpi5.conf fails fast: $msg"
        else
            echo "cross_test.sh: aarch64 phasecam on board/rpi5.conf: exit $rc, '$msg'"; bin_rc=1
        fi
    fi
    t4=$(date +%s)
    echo "cross_test.sh: install $((t1 - t0)) s, build $((t2 - t1)) s, suites $((t3 - t2)) s, binary $((t4 - t3)) s, total $((t4 - t0)) s"
    [ "$suites_rc" = 0 ] && [ "$bin_rc" = 0 ]
}

main "$@"
