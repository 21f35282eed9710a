#!/usr/bin/env bash
# Runs each fuzz target for a set time and prints, per target, the seconds run, executions,
# corpus size and crashes found. Needs cargo-fuzz (`cargo install cargo-fuzz`); stable Rust
# with RUSTC_BOOTSTRAP=1 (libFuzzer's -Z flags), set here.
#
# usage: fuzz/run.sh [-t SECONDS_PER_TARGET] [-j JOBS] [TARGET...]   (default 120 s, all)
#
# Working corpora grow in fuzz/corpus/<target> (ignored by git), seeded from fuzz/seeds;
# crashing inputs land in fuzz/artifacts/<target>. Keep each one, after the fix, in
# fuzz/regressions/<target>/<what-it-broke>: `cargo test -p tactile-fuzz` replays them.
set -euo pipefail
here=$(cd "$(dirname "$0")" && pwd)
cd "$here"
seconds=120
jobs=1
while getopts "t:j:" o; do
    case $o in
        t) seconds=$OPTARG ;;
        j) jobs=$OPTARG ;;
        *) sed -n '2,10p' "$0"; exit 2 ;;
    esac
done
shift $((OPTIND - 1))
targets=("$@")
if [ ${#targets[@]} -eq 0 ]; then
    mapfile -t targets < <(ls fuzz_targets | sed 's/\.rs$//')
fi
export RUSTC_BOOTSTRAP=1
# No sanitizer: the code is safe Rust (ASan would slow every run 2-3x for nothing to find
# there); debug assertions on, so integer overflow panics like in a debug build.
flags=(-s none -a)
cargo fuzz build "${flags[@]}" >&2
mkdir -p logs
printf '%-16s %8s %12s %8s %8s\n' target seconds executions corpus crashes
for t in "${targets[@]}"; do
    mkdir -p "corpus/$t" "artifacts/$t"
    # Model files are larger than libFuzzer's default 4 KiB input limit.
    max_len=65536
    before=$(ls "artifacts/$t" | wc -l)
    start=$(date +%s)
    cargo fuzz run "${flags[@]}" "$t" "corpus/$t" "seeds/$t" -- \
        -max_total_time="$seconds" -max_len=$max_len -rss_limit_mb=2048 -malloc_limit_mb=512 \
        -timeout=10 -jobs="$jobs" -workers="$jobs" -print_final_stats=1 \
        >"logs/$t.log" 2>&1 || true
    took=$(( $(date +%s) - start ))
    execs=$(grep -ho 'stat::number_of_executed_units: *[0-9]*' "logs/$t.log" fuzz-*.log 2>/dev/null | awk '{s+=$2} END {print s+0}')
    crashes=$(( $(ls "artifacts/$t" | wc -l) - before ))
    printf '%-16s %8d %12d %8d %8d\n' "$t" "$took" "$execs" "$(ls "corpus/$t" | wc -l)" "$crashes"
    rm -f fuzz-*.log
done
