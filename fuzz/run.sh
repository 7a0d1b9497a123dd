#!/usr/bin/env bash
# Runs fuzz targets for a bounded time each: fuzz/run.sh SECONDS [TARGET...]
# (all six by default). A crash, out-of-memory, oversized allocation or
# hang stops that target's run and is saved under fuzz/artifacts/<target>/.
# (libFuzzer's -fork mode, which goes on after a finding, stopped logging
# and overran -max_total_time here.)
# Needs `cargo fuzz` (cargo install cargo-fuzz); the build asks for
# nightly features, given on the stable toolchain by RUSTC_BOOTSTRAP=1.
# Each target's log is fuzz/logs/<target>.log; its last line says how many
# inputs it ran.
set -euo pipefail
here=$(cd "$(dirname "$0")" && pwd)
seconds=${1:?usage: fuzz/run.sh SECONDS [TARGET...]}
shift
targets=("$@")
[ ${#targets[@]} -gt 0 ] || targets=(study gun sample csv readback parquet)
cd "$here"
[ -d corpus ] || ./seed.sh
export RUSTC_BOOTSTRAP=1
cargo fuzz build -s none -O >/dev/null 2>&1 || cargo fuzz build -s none -O
mkdir -p logs
for t in "${targets[@]}"; do
    mkdir -p "artifacts/$t" "corpus/$t"
    cargo fuzz run -s none -O "$t" "corpus/$t" -- \
        -max_total_time="$seconds" -timeout=20 -rss_limit_mb=2048 -malloc_limit_mb=1024 -max_len=65536 \
        -print_final_stats=1 -artifact_prefix="artifacts/$t/" > "logs/$t.log" 2>&1 || true
    echo "$t: $(grep -E '^Done [0-9]+ runs' "logs/$t.log" | tail -1)"
    # crash-, oom-, timeout- and leak- files are findings; a slow- file is
    # an input that took over 10 s (reported, not a failure).
    echo "$t: $(find "artifacts/$t" -type f ! -name 'slow-*' | wc -l) findings, $(find "artifacts/$t" -type f -name 'slow-*' | wc -l) slow inputs in artifacts/$t"
done
