#!/usr/bin/env bash
# The stock ROS 2 Jazzy command line (ros2cli, launch, launch_ros) in .venv, for the tests
# that drive the graph with the tools a lab types (tests/test_stock_*.py). They come from
# ../shared/ros2-tools (unmodified upstream sources, not part of this repository); where that
# folder is missing, nothing is installed and those tests skip, saying so.
#
#   tools/ros2-tools.sh        install when missing or when the tarballs changed
set -euo pipefail
root=$(cd "$(dirname "$0")/.." && pwd)
venv="$root/.venv"
src="$root/../shared/ros2-tools"
stamp="$venv/.pendubot-ros2-tools"
if [ ! -x "$src/install.sh" ]; then
    echo "[ros2-tools] $src not found: the stock-tool tests will skip" >&2
    exit 0
fi
want=$(cat "$src"/*.tar.gz "$src/install.sh" | sha256sum | cut -d' ' -f1)
if [ -x "$venv/bin/ros2" ] && [ -f "$stamp" ] && [ "$(cat "$stamp")" = "$want" ]; then
    exit 0
fi
echo "[ros2-tools] installing the stock ros2 command into $venv" >&2
bash "$src/install.sh" "$venv" >&2
echo "$want" > "$stamp"
