"""What a Python user expects: errors as exceptions of their kind, the GIL
released while solving, Ctrl-C that stops a run and leaves it resumable,
forked workers that do not hang, and a stub that matches the module."""

from __future__ import annotations

import json
import multiprocessing
import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path
from typing import Any

import polars as pl
import pytest
from conftest import ROOT, cli, write_json
from polars.testing import assert_frame_equal

import backlash


def test_input_errors_name_the_field_and_are_value_errors(tmp_path: Path) -> None:
    with pytest.raises(backlash.InputError) as e:
        backlash.simulate(k=-1)
    assert e.value.field == "k"
    assert "must be > 0" in str(e.value) and "-1" in str(e.value)
    assert isinstance(e.value, ValueError) and isinstance(e.value, backlash.BacklashError)

    with pytest.raises(backlash.InputError) as e:
        backlash.run({"name": "bad", "grid": {"kk": [1, 2]}})
    assert e.value.field == "grid.kk"
    # The message names the dict, not the temporary file it was written to.
    assert "<dict>" in str(e.value) or ".backlash-study-" not in str(e.value)

    with pytest.raises(backlash.InputError) as e:
        backlash.simulate(t_end=1e-3)
    assert e.value.field == "t_end"

    with pytest.raises(backlash.InputError):
        backlash.gun(preset="nosuch")
    with pytest.raises(backlash.InputError):
        backlash.simulate(gun=42)  # type: ignore[arg-type]
    with pytest.raises(backlash.InputError):
        backlash.run({"name": "x", "grid": {"k": [2e7]}}, progress="yes")  # type: ignore[arg-type]
    with pytest.raises(backlash.InputError):
        backlash.rank(tmp_path / "nothing-here")


def test_a_failed_case_raises_case_failed() -> None:
    with pytest.raises(backlash.CaseFailed) as e:
        backlash.simulate(J_k0=20)
    assert isinstance(e.value, RuntimeError) and isinstance(e.value, backlash.BacklashError)
    assert "J(t)" in str(e.value)


def test_a_study_with_failed_cases_is_a_result() -> None:
    results = backlash.run({"name": "fails", "grid": {"J_k0": [2155, 20, 3000]}}, progress=False)
    assert results.cases.height == 3
    assert results.cases["status"].to_list() == ["ok", "failed", "ok"]
    assert "J(t)" in results.cases["error"][1]


def test_a_missing_gun_file_names_the_gun_argument(tmp_path: Path) -> None:
    with pytest.raises(backlash.InputError) as e:
        backlash.simulate(tmp_path / "missing.json")
    assert e.value.field == "gun"
    assert "missing.json" in str(e.value) and "cannot read it" in str(e.value)


def test_other_errors_are_backlash_errors(tmp_path: Path) -> None:
    (tmp_path / "r").mkdir()
    (tmp_path / "r" / "study.json").write_text("{}")
    (tmp_path / "r" / "cases.parquet").write_bytes(b"PAR1 not really")
    with pytest.raises(backlash.BacklashError):
        backlash.Results(tmp_path / "r")


GIL = r"""
import os, sys, threading, backlash
study, out, gate = sys.argv[1], sys.argv[2], sys.argv[3]
# The run is held by the runner's test hook once it has begun (its folder
# locked, nothing solved yet), inside the engine, while the gate file exists.
os.environ["BACKLASH_TEST_PAUSE"] = "started:" + gate
open(gate, "w").close()
rows, errors = [], []
def run():
    try:
        rows.append(backlash.run(study, out=out, progress=False).cases.height)
    except BaseException as e:
        errors.append(repr(e))
t = threading.Thread(target=run)
t.start()
# Were the GIL held for the run, this thread could not run Python, let alone
# enter the engine, until the run returned, and the run never returns while
# the gate exists: the process would hang (the test's 120 s guard).
while not os.path.exists(gate + ".reached") and t.is_alive():
    t.join(0.002)
print("held" if os.path.exists(gate + ".reached") else f"the run ended first: {errors}", file=sys.stderr, flush=True)
gamma = backlash.simulate()["gamma_exit"]
print("simulated while held", file=sys.stderr, flush=True)
os.remove(gate)
t.join()
print(rows[0] if rows else errors, gamma)
"""


def test_two_threads_solve_at_once_because_the_gil_is_released(tmp_path: Path) -> None:
    # One call into the engine (a 50 000-case run), held inside it by the
    # runner's test hook, while a second thread calls simulate: it can only
    # return if the run released the GIL. Synchronised, not timed (120 s is
    # a hang guard; what the child had reached is printed if it is hit).
    study = ROOT / "studies" / "bench_50k.json"
    child = subprocess.Popen(
        [sys.executable, "-c", GIL, str(study), str(tmp_path / "out"), str(tmp_path / "gate")],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    try:
        out, err = child.communicate(timeout=120)
    except subprocess.TimeoutExpired:
        child.kill()
        out, err = child.communicate()
        pytest.fail(f"the child hung; it had printed: {err!r} {out!r}")
    assert child.returncode == 0, err
    assert "held" in err and "simulated while held" in err, err
    rows, gamma = out.split()
    assert int(rows) == 50_000
    assert float(gamma) == backlash.simulate()["gamma_exit"]


CHILD = r"""
import sys, backlash
def progress(done, total):
    print(done, total, flush=True)
try:
    backlash.run(sys.argv[1], out=sys.argv[2], progress=progress, jobs=2)
    print("finished", flush=True)
except KeyboardInterrupt:
    print("interrupted", flush=True)
"""


def test_ctrl_c_stops_a_run_at_once_and_leaves_it_resumable(tmp_path: Path) -> None:
    study = ROOT / "studies" / "bench_1m.json"
    out = tmp_path / "out"
    # The run is held by the runner's test hook after its first chunk (while
    # the gate file exists); SIGINT is sent there, then the run let go: it
    # must stop, not finish, writing at most the chunks already in flight
    # (three) after the one held. Synchronised, not timed.
    gate = tmp_path / "gate"
    gate.touch()
    env = dict(os.environ, BACKLASH_TEST_PAUSE=f"part-1:{gate}")
    child = subprocess.Popen(
        [sys.executable, "-c", CHILD, str(study), str(out)],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        env=env,
    )
    try:
        reached = Path(f"{gate}.reached")
        deadline = time.monotonic() + 120  # a hang guard, not a timing bound
        while not reached.exists():
            assert child.poll() is None, child.stderr.read() if child.stderr else ""
            assert time.monotonic() < deadline, "the run did not reach its first chunk"
            time.sleep(0.002)
        child.send_signal(signal.SIGINT)
        gate.unlink()
        rest, err = child.communicate(timeout=120)
    finally:
        if child.poll() is None:
            child.kill()
            child.wait()
    assert rest.splitlines()[-1] == "interrupted", err
    parts = list((out / "bench_1m" / ".parts").glob("cases-*"))
    print(f"{len(parts)} of 123 chunks written when stopped")
    assert 1 <= len(parts) <= 4, len(parts)
    folder = out / "bench_1m"
    # Nothing under a final name: no tables, only the parts to resume from.
    finals = {p.name for p in folder.iterdir()}
    assert "cases.parquet" not in finals, finals
    assert not [p for p in folder.rglob("*") if p.is_file() and ".partial" in p.name and p.parent == folder]
    # Resumed, it ends with the tables a whole run writes.
    resumed = backlash.run(study, out=out, resume=True, progress=False)
    assert resumed.cases.height == 1_000_000
    cli("run", study, "-o", tmp_path / "cli", "--quiet")
    assert_frame_equal(resumed.cases, pl.read_parquet(tmp_path / "cli" / "bench_1m" / "cases.parquet"), check_exact=True)


FORKS = r"""
import multiprocessing, backlash

def simulate(i):
    return float(backlash.simulate(k=1.6e7 + i)["gamma_exit"])

def run(i):
    try:
        return str(backlash.run({"name": f"f{i}", "grid": {"k": [1.6e7, 2e7]}}, progress=False).cases.height)
    except backlash.BacklashError as e:
        return str(e)

if __name__ == "__main__":
    fork = multiprocessing.get_context("fork")
    # Workers forked before the parent touches a table run studies.
    with fork.Pool(2) as pool:
        assert pool.map_async(run, range(2)).get(timeout=120) == ["2", "2"]
    # After it has (polars' threads are not copied by fork): simulate still
    # runs, a study is refused at once with what to do instead.
    backlash.run({"name": "parent", "grid": {"k": [1.6e7, 2e7]}}, progress=False)
    expected = [simulate(i) for i in range(4)]
    with fork.Pool(2) as pool:
        assert pool.map_async(simulate, range(4)).get(timeout=120) == expected
        refused = pool.map_async(run, range(2)).get(timeout=120)
    assert all("forked from process" in r and "spawn" in r for r in refused), refused
    # The remedy the message gives works.
    with multiprocessing.get_context("spawn").Pool(2) as pool:
        assert pool.map_async(run, range(2)).get(timeout=120) == ["2", "2"]
    print("ok")
"""


@pytest.mark.skipif(sys.platform != "linux", reason="fork is the default start method on Linux only")
def test_forked_workers_do_not_hang(tmp_path: Path) -> None:
    # In a fresh interpreter, whose parent has not used the engine yet.
    script = tmp_path / "forks.py"
    script.write_text(FORKS)
    done = subprocess.run([sys.executable, str(script)], capture_output=True, text=True, cwd=tmp_path, timeout=600)
    assert done.returncode == 0 and done.stdout.strip() == "ok", done.stdout + done.stderr


def test_the_stub_matches_the_module(tmp_path: Path) -> None:
    # (From outside python/, whose backlash/ has no compiled module: the
    # installed package, stub and all, is checked.)
    done = subprocess.run(
        [sys.executable, "-m", "mypy.stubtest", "backlash._backlash"], capture_output=True, text=True, cwd=tmp_path
    )
    assert done.returncode == 0, done.stdout + done.stderr


def test_every_function_is_documented() -> None:
    for name in backlash.__all__:
        value = getattr(backlash, name)
        if callable(value):
            assert value.__doc__ and len(value.__doc__) > 40, name
