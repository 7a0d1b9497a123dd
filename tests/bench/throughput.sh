#!/usr/bin/env bash
# The batched solver's throughput target (BENCHMARKS.md): runs
# `studies/bench_1m.json` and `studies/bench_50k.json` end to end (reductions
# only, cases.parquet written) ROUNDS times each, in turn, and prints every
# run's wall time and peak RSS, then per study the median, the spread, the
# cases per second at the median and how many runs met the target
# (1M in <= 4 s, 50k in <= 0.2 s: 250 000 cases/s).
#
#   tests/bench/throughput.sh [ROUNDS] [JOBS]     (defaults 5 and 2)
#
# A benchmark, not a test: CI does not run it, and no timing is asserted
# anywhere. Build first (`cargo build --release`); BACKLASH names another
# binary. The machine this project runs on changes speed by up to 2x from
# one minute to the next, so compare medians taken at the same time (or
# paired runs of two binaries), never single runs.
set -euo pipefail
cd "$(dirname "$0")/../.."
rounds=${1:-5}
jobs=${2:-2}
bin=${BACKLASH:-${CARGO_TARGET_DIR:-target}/release/backlash}
[ -x "$bin" ] || { echo "no binary at $bin: run cargo build --release first (or set BACKLASH)" >&2; exit 2; }
out=$(mktemp -d)
trap 'rm -rf "$out"' EXIT
log="$out/runs.txt"

# One run: "<study> <wall ms> <peak RSS kB>" appended to the log.
run() {
    local study=$1 t0 t1 rss
    rm -rf "$out/o"
    t0=$(date +%s%N)
    if [ -x /usr/bin/time ]; then
        # time's figure to a file of its own: the run's errors stay on stderr.
        /usr/bin/time -o "$out/rss" -f %M "$bin" run "studies/$study.json" -o "$out/o" --quiet --jobs "$jobs" >/dev/null
        rss=$(cat "$out/rss")
    else
        "$bin" run "studies/$study.json" -o "$out/o" --quiet --jobs "$jobs" >/dev/null
        rss=NA
    fi
    t1=$(date +%s%N)
    local ms=$(((t1 - t0) / 1000000))
    echo "$study $ms $rss" >>"$log"
    printf '%s  %-9s %6d ms  peak RSS %s kB\n' "$(date -u +%H:%M:%S)" "$study" "$ms" "$rss"
}

echo "$("$bin" --version), $jobs thread(s), $rounds rounds, $(date -u +%Y-%m-%dT%H:%MZ)"
for _ in $(seq "$rounds"); do
    run bench_1m
    for _ in 1 2; do run bench_50k; done
done

# Median (upper of the middle two for an even count), min, max, runs in target.
summary() {
    local study=$1 cases=$2 target_ms=$3
    awk -v s="$study" -v n="$cases" -v lim="$target_ms" '
        $1 == s { t[++k] = $2 }
        END {
            if (k == 0) exit
            for (i = 1; i <= k; i++) for (j = i + 1; j <= k; j++) if (t[j] < t[i]) { x = t[i]; t[i] = t[j]; t[j] = x }
            m = t[int(k / 2) + 1]; ok = 0
            for (i = 1; i <= k; i++) if (t[i] <= lim) ok++
            printf "%-9s median %6d ms (%d-%d ms over %d runs)  %9.0f cases/s at the median  %d of %d within %d ms\n", s, m, t[1], t[k], k, n / (m / 1000), ok, k, lim
        }' "$log"
}
summary bench_1m 1000000 4000
summary bench_50k 50000 200
