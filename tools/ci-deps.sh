#!/usr/bin/env bash
# System packages the tests use beyond Python 3.11 and gcc: the AVR toolchain for the
# firmware build, and simavr for the emulated board (firmware/emu, tests/test_emulated_board.py).
# Safe to run again; each group is skipped where it is already installed. Where one cannot
# be installed, the tests that need it skip and say why.
set -euo pipefail
updated=0
install() {  # what-for, packages...
    local what=$1; shift
    if [ "$(id -u)" != 0 ] || ! command -v apt-get >/dev/null 2>&1; then
        echo "[ci-deps] $what: missing $* and cannot apt-get install them; its tests will skip" >&2
        return 0
    fi
    [ $updated = 1 ] || { apt-get update -qq >/dev/null; updated=1; }
    DEBIAN_FRONTEND=noninteractive apt-get install -y -qq "$@" >/dev/null \
        || echo "[ci-deps] $what: apt-get install $* failed; its tests will skip" >&2
}
command -v avr-gcc >/dev/null 2>&1 || install "firmware cross-build" gcc-avr avr-libc binutils-avr
[ -f /usr/include/simavr/sim_avr.h ] || install "emulated board" simavr libsimavr-dev libsimavrparts1 pkg-config
