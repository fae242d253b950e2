#!/usr/bin/env bash
# System packages the tests use beyond Python 3.11 and gcc: the AVR toolchain for the
# firmware build. Safe to run again; skipped where avr-gcc already exists.
set -euo pipefail
if ! command -v avr-gcc >/dev/null 2>&1; then
    if [ "$(id -u)" = 0 ] && command -v apt-get >/dev/null 2>&1; then
        apt-get update -qq >/dev/null
        DEBIAN_FRONTEND=noninteractive apt-get install -y -qq gcc-avr avr-libc binutils-avr >/dev/null
    else
        echo "[ci-deps] avr-gcc missing and cannot apt-get install it; firmware cross-build tests will skip" >&2
    fi
fi
