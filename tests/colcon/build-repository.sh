#!/usr/bin/env bash
# This repository as a ROS 2 user's colcon sees it: `colcon build` over the repository (what a
# workspace holding it in src/ crawls) must find exactly msgs/tactile_msgs and ament/tactile,
# build both, and install the daemon where `ros2 run tactile tactile` looks. With the PyPI
# colcon venv of build-workspace.sh (made or reused first), in target/colcon-repo-ws, from a
# prebuilt binary (-DTACTILE_BINARY; no cargo build here). Prints the install prefix on stdout.
# usage: build-repository.sh BINARY
set -euo pipefail
here=$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)
root=$(cd "$here/../.." && pwd)
bin=${1:?usage: build-repository.sh BINARY}
[ -x "$bin" ] || { echo "build-repository: no executable $bin" >&2; exit 1; }
bin=$(cd "$(dirname "$bin")" && pwd)/$(basename "$bin")
"$here/build-workspace.sh" >/dev/null    # the venv and the include links
venv=${TACTILE_COLCON_VENV:-$root/target/colcon-venv}
ws=$root/target/colcon-repo-ws
log() { echo "build-repository: $*" >&2; }
# cargo's target folder holds test venvs whose share/*/package.xml colcon would take for
# packages (ament/tactile's CMake writes this marker too, for users' cargo-built trees).
mkdir -p "$root/target"
touch "$root/target/COLCON_IGNORE"
exec 9>"$ws.lock"
flock 9
rm -rf "$ws"
mkdir -p "$ws"
touch "$ws/COLCON_IGNORE"
run_colcon() {
    (
        cd "$ws"
        env -u COLCON_PREFIX_PATH -u PYTHONPATH -u LD_LIBRARY_PATH -u ROS_DISTRO \
            -u ROS_VERSION -u ROS_PYTHON_VERSION -u AMENT_CURRENT_PREFIX \
            PATH="$venv/bin:$PATH" AMENT_PREFIX_PATH="$venv" CMAKE_PREFIX_PATH="$venv" \
            COLCON_HOME="$ws/.colcon" "$venv/bin/colcon" "$@"
    )
}
found=$(run_colcon list --base-paths "$root" --names-only | sort | tr '\n' ' ')
log "packages found: $found"
[ "$found" = "tactile tactile_msgs " ] || { log "expected exactly tactile and tactile_msgs"; exit 1; }
log "colcon build (logs in $ws/log)"
run_colcon build --base-paths "$root" --build-base "$ws/build" --install-base "$ws/install" \
    --merge-install --event-handlers console_stderr- parallel_status- \
    --cmake-args -DBUILD_TESTING=OFF -DPython3_EXECUTABLE="$venv/bin/python3" -Wno-deprecated \
    -DTACTILE_BINARY="$bin" >&2 || {
    for f in "$ws"/log/latest_build/*/stderr.log; do
        [ -s "$f" ] && { echo "--- $f" >&2; tail -n 40 "$f" >&2; }
    done
    log "colcon build failed"
    exit 1
}
echo "$ws/install"
