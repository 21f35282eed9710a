#!/usr/bin/env bash
# Builds the project's ROS 2 interface package with colcon, from PyPI only, and prints the path
# of the workspace's install/setup.bash on stdout (progress goes to stderr).
#
# Why: the daemon's messages (msgs/tactile_msgs) must build with a real ROS 2 toolchain
# (colcon + ament_cmake + rosidl), and the Python tests want the real generated Python types
# of tactile_msgs, vision_msgs and xela_server_ros2 next to rclpy. There is no ROS install on
# these machines (no apt ROS, no network but PyPI, crates.io and Debian), but ROS 2 Jazzy's
# build tools and libraries are on PyPI as wheels (ros-jazzy-*), so:
#
#   1. a venv (target/colcon-venv, Python 3.11 like target/py-venv, since the wheels are cp311)
#      gets the pinned packages of tests/colcon/requirements.txt: colcon with its ROS, CMake and
#      bash extensions, cmake, empy 3, catkin-pkg, ament_cmake, rosidl and Jazzy's std_msgs;
#   2. the wheels' CMake configs (the exported targets of *__rosidl_generator_py) name the
#      include folders of the Python they were built with, /opt/python/cp311-cp311/include/
#      python3.11 and .../site-packages/numpy/_core/include, and CMake refuses imported
#      targets whose include folders are missing: those two paths are made symlinks to the
#      venv's real Python and NumPy include folders (needs root; only when missing or links);
#   3. a workspace target/colcon-ws/src is laid out anew: a copy of msgs/tactile_msgs, and two
#      test-only packages generated here from the upstream copies in msgs/reference (which has a
#      COLCON_IGNORE and must stay a non-package): vision_msgs (Classification,
#      ObjectHypothesis; depends on std_msgs) and xela_server_ros2 (SensStream, SensorFull,
#      Taxel, Forces);
#   4. `colcon build --merge-install` with BUILD_TESTING=OFF, only the venv as underlay;
#   5. a stamp (install/.inputs.sha256) records a hash of the inputs: this script,
#      requirements.txt, the .msg and package files used, and the Python version. When it
#      matches, nothing is done but printing the path. The venv has its own stamp (the hash of
#      requirements.txt and the Python version), so a message change does not remake it.
#
# Using the result with the rclpy venv (target/py-venv, made by tests/python/ensure-venv.sh):
#   set +u; source "$(tests/colcon/build-workspace.sh)"; set -u   # (colcon's scripts fail
#       under set -u) sets AMENT_PREFIX_PATH, CMAKE_PREFIX_PATH, COLCON_PREFIX_PATH,
#       PYTHONPATH and LD_LIBRARY_PATH to the one install prefix (merge install)
#   target/py-venv/bin/python -c 'from tactile_msgs.msg import TactileInference'
# Or without sourcing, with prefix=target/colcon-ws/install, what rclpy needs is
#   PYTHONPATH=$prefix/lib/python3.11/site-packages  (the generated Python packages)
#   LD_LIBRARY_PATH=$prefix/lib  (the typesupport libraries rclpy loads by name; without it
#       publishers and subscriptions fail with "Could not import 'rosidl_typesupport_c'")
#   AMENT_PREFIX_PATH=$prefix  (ament index: not needed by rclpy, by ros2 tools and colcon)
# set before the python starts (the rclpy wheels' bootstrapper re-executes python with
# LD_LIBRARY_PATH extended by the venv's libraries, keeping what is set).
# crates/tactile/tests/colcon.rs does that and runs rclpy with the types against the daemon.
#
# Environment: TACTILE_COLCON_VENV, TACTILE_COLCON_WS (folders, defaults under target/),
# TACTILE_COLCON_PYTHON (a Python 3.11; default python3.11, else python3),
# TACTILE_COLCON_WORKERS (colcon --parallel-workers, default 1), TACTILE_COLCON_FORCE=1
# (rebuild even when the stamp matches). Safe to call from several tests at once (flock).
set -euo pipefail

here=$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)
root=$(cd "$here/../.." && pwd)
venv=${TACTILE_COLCON_VENV:-$root/target/colcon-venv}
ws=${TACTILE_COLCON_WS:-$root/target/colcon-ws}
req=$here/requirements.txt
workers=${TACTILE_COLCON_WORKERS:-1}
t0=$SECONDS

log() { echo "build-workspace: [$((SECONDS - t0))s] $*" >&2; }
die() { echo "build-workspace: error: $*" >&2; exit 1; }

# --- Python 3.11 (the ros-jazzy wheels on PyPI are cp311 only) ---------------------------
py=${TACTILE_COLCON_PYTHON:-}
if [ -z "$py" ]; then
    if command -v python3.11 >/dev/null 2>&1; then py=python3.11; else py=python3; fi
fi
pyver=$("$py" -c 'import sys; print("%d.%d" % sys.version_info[:2])') ||
    die "cannot run $py"
[ "$pyver" = 3.11 ] || die "$py is Python $pyver; the ros-jazzy PyPI wheels need Python 3.11 (set TACTILE_COLCON_PYTHON)"
pyfull=$("$py" -c 'import sys; print(sys.version.split()[0])')

# --- the inputs' hash ---------------------------------------------------------------------
# The message folders used (relative to the repository root).
ref_vision=msgs/reference/vision_msgs/msg
ref_xela=msgs/reference/xela_server_ros2/msg
inputs_hash() {
    (
        cd "$root"
        printf 'python %s\n' "$pyfull"
        for f in tests/colcon/build-workspace.sh tests/colcon/requirements.txt; do
            printf '%s %s\n' "$f" "$(sha256sum <"$f" | cut -d' ' -f1)"
        done
        find msgs/tactile_msgs "$ref_vision" "$ref_xela" -type f -print0 | LC_ALL=C sort -z |
            while IFS= read -r -d '' f; do
                printf '%s %s\n' "$f" "$(sha256sum <"$f" | cut -d' ' -f1)"
            done
    ) | sha256sum | cut -d' ' -f1
}

mkdir -p "$(dirname "$ws")" "$(dirname "$venv")"
exec 9>"$ws.lock"
flock 9

want=$(inputs_hash)
stamp=$ws/install/.inputs.sha256

# --- 1. the colcon venv -------------------------------------------------------------------
venv_want=$( (printf 'python %s\n' "$pyfull"; cat "$req") | sha256sum | cut -d' ' -f1)
venv_stamp=$venv/.requirements.sha256
if [ ! -x "$venv/bin/colcon" ] || [ "$(cat "$venv_stamp" 2>/dev/null)" != "$venv_want" ]; then
    log "creating $venv ($(grep -c '^[^#]' "$req") pinned packages, Python $pyfull)"
    rm -rf "$venv"
    "$py" -m venv "$venv"
    "$venv/bin/python" -m pip install --quiet --disable-pip-version-check -r "$req" >&2
    echo "$venv_want" >"$venv_stamp"
    log "venv ready"
else
    log "venv $venv is up to date"
fi
vpy=$venv/bin/python3

# --- 2. the include folders the wheels' CMake configs name ---------------------------------
pyinc=$("$vpy" -c 'import sysconfig; print(sysconfig.get_paths()["include"])')
npinc=$("$vpy" -c 'import numpy; print(numpy.get_include())')
[ -f "$pyinc/Python.h" ] || die "no Python.h in $pyinc (the Python $pyfull headers are needed)"
[ -f "$npinc/numpy/arrayobject.h" ] || die "no numpy/arrayobject.h in $npinc"
link_dir() { # link_dir PATH TARGET: make PATH a symlink to TARGET unless PATH is a real folder
    local path=$1 target=$2
    if [ -d "$path" ] && [ ! -L "$path" ]; then
        log "$path is a real folder; leaving it"
        return
    fi
    if [ "$(readlink "$path" 2>/dev/null)" != "$target" ]; then
        if ! { mkdir -p "$(dirname "$path")" && ln -sfn "$target" "$path"; } 2>/dev/null; then
            die "cannot make $path -> $target (run as root, or create that link once by hand)"
        fi
        log "linked $path -> $target"
    fi
}
link_dir /opt/python/cp311-cp311/include/python3.11 "$pyinc"
link_dir /opt/python/cp311-cp311/lib/python3.11/site-packages/numpy/_core/include "$npinc"

# Up to date only after the links: they are machine-wide, and another checkout's venv (since
# deleted) may be what they point at.
if [ "${TACTILE_COLCON_FORCE:-0}" != 1 ] && [ -f "$ws/install/setup.bash" ] &&
    [ "$(cat "$stamp" 2>/dev/null)" = "$want" ]; then
    log "up to date (inputs $want)"
    echo "$ws/install/setup.bash"
    exit 0
fi
log "inputs $want: building $ws"

# --- 3. the workspace -----------------------------------------------------------------------
rm -rf "$ws"
mkdir -p "$ws/src"
# COLCON_IGNORE in the workspace root and the venv (whose share/*/package.xml look like
# packages): a colcon run over a ROS workspace holding this repository must not find them.
# The build below crawls src only (--base-paths src), which a marker above does not affect.
touch "$ws/COLCON_IGNORE" "$venv/COLCON_IGNORE"
cp -a "$root/msgs/tactile_msgs" "$ws/src/tactile_msgs"

# gen_pkg NAME VERSION DESCRIPTION SRC_DIR DEP...: an ament_cmake interface package holding
# copies of SRC_DIR/*.msg, depending on DEP... (message packages).
gen_pkg() {
    local name=$1 version=$2 desc=$3 src=$4
    shift 4
    local dir=$ws/src/$name d msgs=() f
    mkdir -p "$dir/msg"
    cp "$root/$src"/*.msg "$dir/msg/"
    for f in "$dir"/msg/*.msg; do msgs+=("\"msg/$(basename "$f")\""); done
    {
        cat <<EOF
<?xml version="1.0"?>
<package format="3">
  <name>$name</name>
  <version>$version</version>
  <description>$desc (generated by tactile's tests/colcon/build-workspace.sh, test use only)</description>
  <maintainer email="tactile@example.com">tactile developers</maintainer>
  <license>Apache-2.0</license>
  <buildtool_depend>ament_cmake</buildtool_depend>
  <buildtool_depend>rosidl_default_generators</buildtool_depend>
EOF
        for d in "$@"; do echo "  <depend>$d</depend>"; done
        cat <<EOF
  <exec_depend>rosidl_default_runtime</exec_depend>
  <member_of_group>rosidl_interface_packages</member_of_group>
  <export>
    <build_type>ament_cmake</build_type>
  </export>
</package>
EOF
    } >"$dir/package.xml"
    {
        echo "cmake_minimum_required(VERSION 3.8)"
        echo "project($name)"
        echo "find_package(ament_cmake REQUIRED)"
        echo "find_package(rosidl_default_generators REQUIRED)"
        for d in "$@"; do echo "find_package($d REQUIRED)"; done
        echo "rosidl_generate_interfaces(\${PROJECT_NAME}"
        printf '  %s\n' "${msgs[@]}"
        [ $# -eq 0 ] || echo "  DEPENDENCIES $*"
        echo ")"
        echo "ament_export_dependencies(rosidl_default_runtime)"
        echo "ament_package()"
    } >"$dir/CMakeLists.txt"
}
gen_pkg vision_msgs 4.1.1 "vision_msgs messages from msgs/reference (upstream 4.1.1)" \
    "$ref_vision" std_msgs
gen_pkg xela_server_ros2 0.0.0 "XELA server messages from msgs/reference" "$ref_xela"
log "workspace laid out: $(cd "$ws/src" && echo *)"

# --- 4. colcon build ------------------------------------------------------------------------
# Only the venv as underlay, whatever ROS setup the caller has sourced; no ~/.colcon defaults.
log "colcon build (--parallel-workers $workers; logs in $ws/log)"
(
    cd "$ws"
    env -u COLCON_PREFIX_PATH -u PYTHONPATH -u LD_LIBRARY_PATH -u ROS_DISTRO \
        -u ROS_VERSION -u ROS_PYTHON_VERSION -u AMENT_CURRENT_PREFIX \
        PATH="$venv/bin:$PATH" \
        AMENT_PREFIX_PATH="$venv" \
        CMAKE_PREFIX_PATH="$venv" \
        COLCON_HOME="$ws/.colcon" \
        "$venv/bin/colcon" build --base-paths src --merge-install --parallel-workers "$workers" \
        --event-handlers console_stderr- parallel_status- \
        --cmake-args -DBUILD_TESTING=OFF -DPython3_EXECUTABLE="$vpy" -Wno-deprecated
) >&2 || {
    for f in "$ws"/log/latest_build/*/stderr.log; do
        [ -s "$f" ] && { echo "--- $f" >&2; tail -n 40 "$f" >&2; }
    done
    die "colcon build failed (logs in $ws/log/latest_build)"
}
[ -f "$ws/install/setup.bash" ] || die "colcon made no $ws/install/setup.bash (is colcon-bash installed?)"

echo "$want" >"$stamp"
log "built $(cd "$ws/src" && echo *)"
echo "$ws/install/setup.bash"
