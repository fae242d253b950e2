#!/usr/bin/env bash
# make test: the tests that start no process on two workers (pure code: their outcome does
# not depend on the machine's timing), then the process tests one at a time (graphs, pty
# devices, compilers: each has the machine to itself). Arguments go to both pytest runs.
# Exit status: the first failing run's, 0 when both pass; a run that selects nothing
# (pytest's 5, e.g. with -k) counts as passed unless neither selects anything.
set -u
cd "$(dirname "$0")/.."
status=0
empty=0

pass() {
    .venv/bin/python -m pytest tests "$@"
    local rc=$?
    if [ "$rc" -eq 5 ]; then
        empty=$((empty + 1))
    elif [ "$rc" -ne 0 ] && [ "$status" -eq 0 ]; then
        status=$rc
    fi
}

pass -m "not process" -n 2 "$@"
# the stock ros2 command for the process tests that use it (skipped where it cannot be had)
bash tools/ros2-tools.sh || echo "[test] the stock ros2 tools did not install: their tests skip" >&2
pass -m process "$@"
if [ "$status" -eq 0 ] && [ "$empty" -eq 2 ]; then
    status=5
fi
exit "$status"
