#!/usr/bin/env bash
# Creates (once) the Python venv the tests use, with the packages of requirements.txt from
# PyPI, and prints the path of its python. Safe to call from several tests at once.
set -euo pipefail
here=$(cd "$(dirname "$0")" && pwd)
root=$(cd "$here/../.." && pwd)
venv=${TACTILE_VENV:-$root/target/py-venv}
req="$here/requirements.txt"
stamp="$venv/.requirements.sha256"
want=$(sha256sum "$req" | cut -d' ' -f1)
mkdir -p "$(dirname "$venv")"
exec 9>"$venv.lock"
flock 9
if [ ! -x "$venv/bin/python" ] || [ "$(cat "$stamp" 2>/dev/null)" != "$want" ]; then
    echo "ensure-venv: creating $venv with $(grep -cv '^#' "$req") requirement line(s)" >&2
    python3 -m venv "$venv" >&2
    "$venv/bin/python" -m pip install --quiet --disable-pip-version-check -r "$req" >&2
    echo "$want" >"$stamp"
fi
# Its share/*/package.xml must not look like packages to a colcon run over the repository.
touch "$venv/COLCON_IGNORE"
echo "$venv/bin/python"
