#!/usr/bin/env bash
# Measures the figures of BENCHMARKS.md, area by area, and prints each as a
# median with its spread (min-max) over the runs made:
#
#   tests/bench/figures.sh [AREA ...]      (default: every area)
#
# Areas: solver (one case, one core), batched (the group solver alone),
# throughput (studies end to end, 1 and 2 threads, peak RSS), series (a study
# writing series.parquet), memory (peak RSS at 1M, 3M and 10M cases and of
# series studies of 10 000 and 40 000 cases), accuracy (bench_1m with its
# accuracy check against the same study without it, run by run), sampling
# (the Saltelli and tolerance studies, sensitivity, stats), shards (4 shards
# + merge against one run), clearance (the gear's free play against the
# linear gear), charge (the pressure from a charge against the quintic),
# optimize (the committed optimize_layout at --jobs 2 against --jobs 1), ensemble (sampled guns,
# each its own kinematics, against the same-size grid; the dispersion study; peak RSS at 3x the
# cases; the lanes' arithmetic alone, bench --ensemble). RUNS scales the number of
# runs (default 5). Build first (`cargo build --release`); BACKLASH names
# another binary. A benchmark, not a test: nothing is asserted, CI does not
# run it. The machine's speed moves by up to 2x within an hour, so quote
# medians taken together, never single runs.
set -euo pipefail
cd "$(dirname "$0")/../.."
bin=${BACKLASH:-${CARGO_TARGET_DIR:-target}/release/backlash}
[ -x "$bin" ] || { echo "no binary at $bin: run cargo build --release first (or set BACKLASH)" >&2; exit 2; }
[ -x /usr/bin/time ] || { echo "needs /usr/bin/time (Debian package time)" >&2; exit 2; }
runs=${RUNS:-5}
work=$(mktemp -d)
trap 'rm -rf "$work"' EXIT

# median/min/max of the numbers on stdin: "median (min-max, n runs)".
stats() {
    sort -g | awk '{ v[NR] = $1 } END { if (NR == 0) { print "no runs"; exit }
        m = (NR % 2) ? v[(NR + 1) / 2] : (v[NR / 2] + v[NR / 2 + 1]) / 2
        printf "%.4g (%.4g-%.4g, %d runs)\n", m, v[1], v[NR], NR }'
}

# timed LABEL N CMD...: N runs of CMD; prints wall s and peak RSS MB.
timed() {
    local label=$1 n=$2
    shift 2
    : >"$work/w"
    : >"$work/r"
    for _ in $(seq "$n"); do
        local t0 t1
        t0=$(date +%s%N)
        /usr/bin/time -o "$work/t" -f "%M" "$@" >/dev/null 2>"$work/err" || { cat "$work/err" >&2; return 1; }
        t1=$(date +%s%N)
        read -r rss <"$work/t"
        echo "$t0 $t1" | awk '{ print ($2 - $1) / 1e9 }' >>"$work/w"
        echo "$rss" | awk '{ print $1 / 1024 }' >>"$work/r"
    done
    printf '%-58s wall s %s\n' "$label" "$(stats <"$work/w")"
    printf '%-58s peak RSS MB %s\n' "" "$(stats <"$work/r")"
}

# run_study LABEL N STUDY CASES [ARGS]: end to end, with cases/s at the median.
run_study() {
    local label=$1 n=$2 study=$3 cases=$4
    shift 4
    run_file "$label" "$n" "studies/$study.json" "$cases" "$@"
}

solver() {
    echo "== solver: one case at a time, one thread (backlash bench --repeat 15)"
    : >"$work/us"
    for _ in $(seq "$runs"); do "$bin" bench --repeat 15 | tail -1 | tee -a "$work/bench.txt" | grep -oE '[0-9.]+ µs' | head -1 | cut -d' ' -f1 >>"$work/us"; done
    printf '%-58s µs per case %s\n' "16 variants, median pass of 15" "$(stats <"$work/us")"
    "$bin" bench --repeat 3 | tail -4
    for r in 1e-7 1e-9 1e-10; do
        printf 'rtol %s: ' "$r"
        "$bin" bench --repeat 7 --rtol "$r" | tail -1
    done
}

batched() {
    echo "== batched: the group solver alone (backlash bench --batched --repeat 15)"
    : >"$work/us"
    for _ in $(seq "$runs"); do "$bin" bench --batched --repeat 15 | tail -1 | tee -a "$work/b.txt" | grep -oE '[0-9.]+ µs' | head -1 | cut -d' ' -f1 >>"$work/us"; done
    printf '%-58s µs per case %s\n' "256 cases of k × ζ × e × d, groups of 256" "$(stats <"$work/us")"
    tail -1 "$work/b.txt"
}

throughput() {
    echo "== throughput: backlash run, reductions only, cases.parquet written"
    run_study "bench_1m, 2 threads" "$runs" bench_1m 1000000 --jobs 2
    run_study "bench_1m, 1 thread" 3 bench_1m 1000000 --jobs 1
    run_study "bench_50k, 2 threads" $((2 * runs)) bench_50k 50000 --jobs 2
    run_study "bench_50k, 1 thread" 3 bench_50k 50000 --jobs 1
    run_study "bench_500k, 2 threads" 3 bench_500k 500000 --jobs 2
    run_study "bench_kinematic (groups of 50), 2 threads" 3 bench_kinematic 50000 --jobs 2
}

series() {
    echo "== series: a study writing series.parquet (10 000 cases, dt 1 ms)"
    run_study "bench_series, 2 threads" 3 bench_series 10000 --jobs 2
}

# variant NAME SED: studies/bench_1m.json (or bench_series.json for a name
# starting with series) renamed NAME and edited by SED, in the work folder.
variant() {
    local from=studies/bench_1m.json
    case $1 in series*) from=studies/bench_series.json ;; sampled*) from=studies/bench_sampled.json ;; esac
    sed -e "s/\"name\": \"[a-z_0-9]*\"/\"name\": \"$1\"/" -e "$2" "$from" >"$work/$1.json"
    echo "$work/$1.json"
}

# run_file LABEL N FILE CASES [ARGS]: run_study for a study file anywhere.
# (Defined below run_study, which calls it: bash looks functions up when
# they are called.)
run_file() {
    local label=$1 n=$2 file=$3 cases=$4
    shift 4
    timed "$label" "$n" sh -c "rm -rf '$work/o'; exec '$bin' run '$file' -o '$work/o' --quiet $*"
    sort -g "$work/w" | awk -v c="$cases" '{ v[NR] = $1 } END { m = (NR % 2) ? v[(NR + 1) / 2] : (v[NR / 2] + v[NR / 2 + 1]) / 2
        printf "%-58s cases/s at the median %.0f\n", "", c / m }'
}

memory() {
    echo "== memory: peak RSS against the number of cases (2 threads)"
    run_study "bench_1m (d × 100: 1 000 000 cases)" "$runs" bench_1m 1000000 --jobs 2
    run_file "d × 300: 3 000 000 cases" 3 "$(variant bench_3m 's/0.6, 100]/0.6, 300]/')" 3000000 --jobs 2
    run_file "d × 1000: 10 000 000 cases" 3 "$(variant bench_10m 's/0.6, 100]/0.6, 1000]/')" 10000000 --jobs 2
    run_study "bench_series (10 000 cases, 5 010 000 series rows)" "$runs" bench_series 10000 --jobs 2
    run_file "series, d × 40 (40 000 cases, 20 040 000 rows)" 3 "$(variant series_40k 's/0.6, 10]/0.6, 40]/')" 40000 --jobs 2
}

accuracy() {
    echo "== accuracy: bench_1m with its default accuracy check against \"accuracy\": false, run by run"
    local off
    off=$(variant bench_1m_off 's/^  "grid": {/  "simulation": { "accuracy": false },\n  "grid": {/')
    : >"$work/on"
    : >"$work/off"
    for _ in $(seq "$runs"); do
        for w in on off; do
            local f=studies/bench_1m.json t0 t1
            [ "$w" = off ] && f=$off
            rm -rf "$work/o"
            t0=$(date +%s%N)
            "$bin" run "$f" -o "$work/o" --quiet --jobs 2 >/dev/null 2>&1
            t1=$(date +%s%N)
            echo "$t0 $t1" | awk '{ print ($2 - $1) / 1e9 }' >>"$work/$w"
        done
    done
    printf '%-58s wall s %s\n' "with the check (default)" "$(stats <"$work/on")"
    printf '%-58s wall s %s\n' "without it" "$(stats <"$work/off")"
    paste "$work/on" "$work/off" | awk '{ print $1 / $2 }' >"$work/ratio"
    printf '%-58s ratio %s\n' "with / without, run by run" "$(stats <"$work/ratio")"
}

sampling() {
    echo "== sampling and sensitivity"
    run_study "sensitivity.json (every case its own kinematics)" 3 sensitivity 40960 --jobs 2
    run_study "tolerances.json (batched)" 3 tolerances 20000 --jobs 2
    "$bin" run studies/sensitivity.json -o "$work/s" --quiet
    "$bin" run studies/tolerances.json -o "$work/s" --quiet
    timed "sensitivity (S1, ST, 1000 bootstrap resamples, figure)" "$runs" "$bin" sensitivity "$work/s/sensitivity"
    timed "stats (20 000 cases, 2 metrics, quantiles, figure)" "$runs" "$bin" stats "$work/s/tolerances"
}

shards() {
    echo "== shards: bench_1m as 4 shards one after the other + merge, against one run"
    : >"$work/one"
    : >"$work/four"
    for _ in $(seq "$runs"); do
        rm -rf "$work/one_o" "$work/four_o"
        local t0 t1
        t0=$(date +%s%N)
        "$bin" run studies/bench_1m.json -o "$work/one_o" --quiet
        t1=$(date +%s%N)
        echo "$t0 $t1" | awk '{ print ($2 - $1) / 1e9 }' >>"$work/one"
        t0=$(date +%s%N)
        for i in 0 1 2 3; do "$bin" run studies/bench_1m.json -o "$work/four_o" --shard "$i/4" --quiet >/dev/null 2>&1; done
        /usr/bin/time -o "$work/m" -f "%e %M" "$bin" merge "$work/four_o/bench_1m" >/dev/null
        t1=$(date +%s%N)
        echo "$t0 $t1" | awk '{ print ($2 - $1) / 1e9 }' >>"$work/four"
        cut -d' ' -f1 "$work/m" >>"$work/merge"
        cmp "$work/one_o/bench_1m/cases.parquet" "$work/four_o/bench_1m/cases.parquet"
    done
    printf '%-58s wall s %s\n' "unsharded" "$(stats <"$work/one")"
    printf '%-58s wall s %s\n' "4 shards + merge" "$(stats <"$work/four")"
    paste "$work/four" "$work/one" | awk '{ print $1 / $2 }' >"$work/ratio"
    printf '%-58s ratio %s\n' "4 shards + merge / unsharded, run by run" "$(stats <"$work/ratio")"
    printf '%-58s wall s %s\n' "merge alone" "$(stats <"$work/merge")"
    echo "(every merged cases.parquet byte-identical to the unsharded one)"
}

clearance() {
    echo "== clearance: bench's 16 variants, linear gear against clearance_up = 5e-4"
    : >"$work/lin"
    : >"$work/cl"
    for _ in $(seq "$runs"); do
        "$bin" bench --repeat 9 | tail -1 | grep -oE '[0-9.]+ µs' | head -1 | cut -d' ' -f1 >>"$work/lin"
        "$bin" bench --repeat 9 --set clearance_up=5e-4 | tail -1 | grep -oE '[0-9.]+ µs' | head -1 | cut -d' ' -f1 >>"$work/cl"
    done
    printf '%-58s µs per case %s\n' "linear gear" "$(stats <"$work/lin")"
    printf '%-58s µs per case %s\n' "clearance_up = 5e-4" "$(stats <"$work/cl")"
    paste "$work/cl" "$work/lin" | awk '{ print $1 / $2 }' >"$work/ratio"
    printf '%-58s ratio %s\n' "clearance / linear, run by run" "$(stats <"$work/ratio")"
}

# in_turn LABEL_A CMD_A LABEL_B CMD_B RATIO LABEL_R: CMD_A and CMD_B (shell
# words, run by eval) in turn, RUNS times each; prints each one's wall s and
# the ratio RATIO ("a/b" or "b/a" of the walls) run by run.
in_turn() {
    local la=$1 a=$2 lb=$3 b=$4 ratio=$5 lr=$6 t0 t1
    : >"$work/ta"
    : >"$work/tb"
    for _ in $(seq "$runs"); do
        t0=$(date +%s%N); eval "$a" >/dev/null; t1=$(date +%s%N)
        echo "$t0 $t1" | awk '{ print ($2 - $1) / 1e9 }' >>"$work/ta"
        t0=$(date +%s%N); eval "$b" >/dev/null; t1=$(date +%s%N)
        echo "$t0 $t1" | awk '{ print ($2 - $1) / 1e9 }' >>"$work/tb"
    done
    printf '%-58s wall s %s\n' "$la" "$(stats <"$work/ta")"
    printf '%-58s wall s %s\n' "$lb" "$(stats <"$work/tb")"
    case $ratio in
        a/b) paste "$work/ta" "$work/tb" ;;
        b/a) paste "$work/tb" "$work/ta" ;;
    esac | awk '{ print $1 / $2 }' >"$work/ratio"
    printf '%-58s ratio %s\n' "$lr" "$(stats <"$work/ratio")"
}

optimize() {
    echo "== optimize: studies/optimize_layout.json at --jobs 2 against --jobs 1, run by run"
    in_turn "optimize_layout --jobs 2" '"$bin" optimize studies/optimize_layout.json -o "$work/o2" --jobs 2' \
        "optimize_layout --jobs 1" '"$bin" optimize studies/optimize_layout.json -o "$work/o1" --jobs 1' \
        a/b "--jobs 2 / --jobs 1, run by run"
}

charge() {
    echo "== charge: the quintic against the pressure from the charge (studies/guns/charge_14_7.json)"
    local ib
    ib=$(python3 -c 'import json; print(json.dumps(json.load(open("studies/guns/charge_14_7.json"))["pressure"]))')
    in_turn "bench_1m (quintic)" '"$bin" run studies/bench_1m.json -o "$work/o" --quiet' \
        "bench_1m_charge" '"$bin" run studies/bench_1m_charge.json -o "$work/o" --quiet' \
        b/a "charge / quintic, run by run"
    : >"$work/cs"
    for _ in $(seq "$runs"); do
        "$bin" bench --repeat 9 --set "pressure=$ib" | tail -1 | grep -oE '[0-9.]+ µs' | head -1 | cut -d' ' -f1 >>"$work/cs"
    done
    printf '%-58s µs per case %s
' "one case alone, charge (bench, one thread)" "$(stats <"$work/cs")"
}

ensemble() {
    echo "== ensemble: cases with their own kinematics in lanes, against the same-size grid, run by run (2 threads)"
    in_turn "bench_sampled (200 000 guns, each its own kinematics)" \
        '"$bin" run studies/bench_sampled.json -o "$work/o" --quiet --jobs 2' \
        "bench_200k (the same number of cases, a grid)" '"$bin" run studies/bench_200k.json -o "$work/o" --quiet --jobs 2' \
        b/a "cases/s sampled / grid, run by run"
    in_turn "bench_dispersion (50 000 rounds, each its own charge)" \
        '"$bin" run studies/bench_dispersion.json -o "$work/o" --quiet --jobs 2' \
        "bench_200k (a grid of 4x the cases)" '"$bin" run studies/bench_200k.json -o "$work/o" --quiet --jobs 2' \
        b/a "wall grid / dispersion, run by run (x 0.25: the cases/s ratio)"
    run_study "bench_sampled (200 000 guns)" 3 bench_sampled 200000 --jobs 2
    run_file "bench_sampled with n × 3 (600 000 guns)" 3 "$(variant sampled_600k 's/"n": 200000/"n": 600000/')" 600000 --jobs 2
    echo "-- the lanes' arithmetic alone against the whole solve and the grid's groups (one thread, in turn)"
    for _ in $(seq "$runs"); do
        "$bin" bench --ensemble --repeat 7 | tail -3
        "$bin" bench --batched --repeat 15 | tail -1
    done
}

areas=("$@")
[ ${#areas[@]} -gt 0 ] || areas=(solver batched throughput series memory accuracy sampling shards clearance charge optimize ensemble)
echo "$("$bin" --version), $(nproc) CPUs, $(date -u +%Y-%m-%dT%H:%MZ)"
for a in "${areas[@]}"; do
    case $a in
        solver | batched | throughput | series | memory | accuracy | sampling | shards | clearance | charge | optimize | ensemble) "$a" ;;
        *) echo "unknown area $a" >&2; exit 2 ;;
    esac
done
