"""What the Python package costs over the engine (BENCHMARKS.md, *Python
package*): nothing is asserted, CI does not run it.

    cargo build --release --example solve_loop && pip install ./python
    python python/bench/overhead.py [RUNS]

1. 10 000 calls of backlash.simulate() in a loop against the Rust loop of
   10 000 single-case solves (examples/solve_loop.rs: each resolves the
   gun, checks the settings, solves and writes the reductions, as
   `backlash simulate --json` does), in turn, RUNS times; the ratio per pair.
2. backlash.run("studies/bench_50k.json") in memory against `backlash run
   studies/bench_50k.json` (both 2 threads), cases/s, in turn, RUNS times.
3. The buffer of `.cases`' abs_max column as the engine holds it and as
   polars holds it: the same address is no copy.

Each figure is printed as the median with its spread (min-max).
"""

from __future__ import annotations

import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import polars as pl

import backlash
from backlash import _backlash

ROOT = Path(__file__).resolve().parents[2]
TARGET = Path(os.environ.get("CARGO_TARGET_DIR", ROOT / "target"))
BIN = Path(os.environ.get("BACKLASH", TARGET / "release" / "backlash"))
LOOP = TARGET / "release" / "examples" / "solve_loop"
N = 10_000


def spread(values: list[float]) -> str:
    return f"{statistics.median(values):.4g} ({min(values):.4g}-{max(values):.4g}, {len(values)} runs)"


def python_loop() -> float:
    t0 = time.perf_counter()
    for _ in range(N):
        backlash.simulate()
    return (time.perf_counter() - t0) / N * 1e6


def rust_loop() -> float:
    out = subprocess.run([str(LOOP), str(N)], capture_output=True, text=True, check=True).stdout
    return float(out.split("\n")[0].split()[1])


def cli_run(out: str) -> float:
    t0 = time.perf_counter()
    subprocess.run([str(BIN), "run", str(ROOT / "studies" / "bench_50k.json"), "-o", out, "--quiet"], check=True, capture_output=True)
    return time.perf_counter() - t0


def python_run() -> float:
    t0 = time.perf_counter()
    results = backlash.run(ROOT / "studies" / "bench_50k.json", progress=False)
    elapsed = time.perf_counter() - t0
    assert results.cases.height == 50_000
    return elapsed


def main() -> None:
    runs = int(sys.argv[1]) if len(sys.argv) > 1 else 5
    for tool in (BIN, LOOP):
        if not tool.exists():
            sys.exit(f"no {tool}: cargo build --release --example solve_loop first")
    python_loop(), rust_loop()  # warm-up
    py, rs = [], []
    for _ in range(runs):
        py.append(python_loop())
        rs.append(rust_loop())
    print(f"simulate(), Python loop     us per call {spread(py)}")
    print(f"single solves, Rust loop    us per call {spread(rs)}")
    print(f"ratio Python/Rust, pairwise             {spread([p / r for p, r in zip(py, rs)])}")

    with tempfile.TemporaryDirectory() as out:
        python_run(), cli_run(out)  # warm-up
        prun, crun = [], []
        for _ in range(runs):
            prun.append(50_000 / python_run())
            crun.append(50_000 / cli_run(out))
    print(f"run(bench_50k) in memory    cases/s {spread(prun)}")
    print(f"backlash run bench_50k      cases/s {spread(crun)}")
    print(f"ratio Python/CLI, pairwise          {spread([p / c for p, c in zip(prun, crun)])}")

    table = _backlash.read_table(str(ROOT / "results" / "fig4_e" / "cases.parquet"))
    df = pl.DataFrame(table)
    engine = table.buffer_address("abs_max")
    polars = df["abs_max"].to_numpy(allow_copy=False).ctypes.data
    print(f"abs_max buffer: engine 0x{engine:x}, polars 0x{polars:x} ({'no copy' if engine == polars else 'COPIED'})")


if __name__ == "__main__":
    main()
