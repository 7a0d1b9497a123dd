#!/usr/bin/env bash
# Seeds each fuzz target's corpus (fuzz/corpus/<target>/) with the committed
# files it reads: the studies, guns, sample blocks, CSV tables, results
# folders' JSON and Parquet tables. Run from anywhere; needs the release
# binary (`cargo build --release`) for the shard and run records.
set -euo pipefail
here=$(cd "$(dirname "$0")" && pwd)
root=$(dirname "$here")
bin=$root/target/release/backlash
corpus=$here/corpus
mkdir -p "$corpus"/{study,gun,sample,csv,readback,parquet}
cd "$root"

put() { # put TARGET FILE: the file under its content's hash
    cp "$2" "$corpus/$1/$(sha1sum "$2" | cut -c1-16)"
}

# Study files, and every study.json a results folder holds.
for f in studies/*.json studies/*/*.json tests/data/*/*.json results/*/study.json; do
    [ -f "$f" ] && put study "$f"
done

# Guns: each study's gun block as a file (one line), and the committed gun
# files, with a few --set lines after them.
tmp=$(mktemp -d)
trap 'rm -rf "$tmp"' EXIT
n=0
for f in studies/*.json studies/*/*.json results/*/study.json; do
    python3 - "$f" "$tmp/gun-$n" <<'PY' && n=$((n + 1)) || true
import json, sys
v = json.load(open(sys.argv[1]))
gun = v.get("gun") if isinstance(v, dict) and "gun" in v else (v if isinstance(v, dict) and ("m" in v or "pressure" in v) else None)
if gun is None:
    sys.exit(1)
open(sys.argv[2], "w").write(json.dumps(gun) + "\nk=1.5e7\nzeta=0.1\npressure.table.t=[0,0.001]\n")
PY
done
for f in $(git ls-files '*gun*.json'); do
    python3 -c "import json,sys; print(json.dumps(json.load(open(sys.argv[1]))))" "$f" > "$tmp/gun-file-$n"
    printf 'J_k0=2000\nrecoil.model=table\n' >> "$tmp/gun-file-$n"
    n=$((n + 1))
done
printf '{"pressure": {"table": {"t": [0, 0.002, 0.004], "p": [0, 3e8, 0]}}, "k": 2e7}\nzeta=0.2\n' > "$tmp/gun-table"
for f in "$tmp"/gun-*; do [ -f "$f" ] && put gun "$f"; done

# Sample blocks of the committed studies.
n=0
for f in studies/*.json studies/*/*.json results/*/study.json; do
    python3 - "$f" "$tmp/sample-$n" <<'PY' && n=$((n + 1)) || true
import json, sys
v = json.load(open(sys.argv[1]))
if not isinstance(v, dict) or "sample" not in v:
    sys.exit(1)
open(sys.argv[2], "w").write(json.dumps(v["sample"]))
PY
done
for f in "$tmp"/sample-*; do [ -f "$f" ] && put sample "$f"; done

# CSV tables.
for f in $(git ls-files '*.csv'); do put csv "$f"; done

# What a results folder holds as JSON, behind the byte that picks the reader:
# 0 study.json, 1 a shard's manifest.json, 2 .parts/run.json.
cat > "$tmp/r.json" <<'JSON'
{"name": "r", "grid": {"e": [0.01, 0.03]}, "simulation": {"t_end": 0.02, "accuracy": false}}
JSON
"$bin" run "$tmp/r.json" -o "$tmp/out" --quiet > /dev/null
"$bin" run "$tmp/r.json" -o "$tmp/out" --shard 0/1 --quiet > /dev/null
hash=$(python3 -c "import json,sys; print(json.load(open(sys.argv[1]))['study_hash'])" "$tmp/out/r/shards/0-of-1/manifest.json")
{ printf '\x00'; cat "$tmp/out/r/study.json"; } > "$tmp/rb-0"
{ printf '\x01'; cat "$tmp/out/r/shards/0-of-1/manifest.json"; } > "$tmp/rb-1"
{ printf '\x02'; printf '{"study_hash": "%s", "version": "backlash 0.1.0", "parts_format": 2, "first": 0, "end": 2, "chunk": 8192, "series": false}' "$hash"; } > "$tmp/rb-2"
for f in results/*/study.json; do { printf '\x00'; cat "$f"; } > "$tmp/rb-s-$(basename "$(dirname "$f")")"; done
for f in "$tmp"/rb-*; do put readback "$f"; done

# Parquet tables: the committed ones under 64 kB, and the fixed study's own.
for f in $(git ls-files 'results/*.parquet' 'tests/data/*.parquet'); do
    [ "$(stat -c %s "$f")" -le 65536 ] && put parquet "$f"
done
put parquet "$tmp/out/r/cases.parquet"
put parquet "$tmp/out/r/shards/0-of-1/cases.parquet"
for t in study gun sample csv readback parquet; do
    echo "$t: $(ls "$corpus/$t" | wc -l) seeds"
done

# The regression corpora: crashers found before and the hand-written seeds.
for t in study gun sample csv readback parquet; do
    for f in tests/data/fuzz/$t/*; do [ -f "$f" ] && put "$t" "$f"; done
done
