#!/usr/bin/env bash
# The project's test command: sets up what the tests need (Debian packages, a Python venv with
# PyPI packages), then runs every test of the workspace.
set -euo pipefail
root=$(cd "$(dirname "$0")/.." && pwd)
cd "$root"
if [ ! -d ../shared/fixtures ]; then
    echo "tests/run.sh: ../shared/fixtures is missing: the tests read the upstream bags there" >&2
    exit 1
fi
echo "== Debian packages for the SROS2 tests" >&2
tests/debian-packages.sh
echo "== python venv for cross-implementation tests" >&2
TACTILE_PYTHON=$(tests/python/ensure-venv.sh)
export TACTILE_PYTHON
echo "== cargo test" >&2
cargo test --workspace --no-fail-fast "$@"
