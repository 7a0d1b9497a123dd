"""Every function of the package against the command line on the same
input: the same numbers, the same tables."""

from __future__ import annotations

import json
import os
import shutil
from pathlib import Path
from typing import Any

import polars as pl
import pytest
from conftest import ROOT, cli, cli_json, write_json
from polars.testing import assert_frame_equal

import backlash


def same_json(a: Any, b: Any) -> None:
    """Equal, floats by their bits (NaN equal to NaN)."""
    assert json.dumps(a, sort_keys=True) == json.dumps(b, sort_keys=True)


def test_version_is_the_command_lines() -> None:
    assert cli("--version").stdout.split()[-1] == backlash.__version__


def test_gun_is_the_command_lines() -> None:
    same_json(backlash.gun(), cli_json("gun"))
    same_json(
        backlash.gun(k=2e7, **{"recoil.K_b": 1500}),
        cli_json("gun", "--set", "k=2e7", "--set", "recoil.K_b=1500"),
    )
    guns = ROOT / "studies" / "guns"
    same_json(backlash.gun(file=guns / "eq19_check.json"), cli_json("gun", "--gun", guns / "eq19_check.json"))


def test_simulate_is_the_command_lines() -> None:
    py = backlash.simulate()
    same_json(py, cli_json("simulate", "--json"))
    assert py["gamma_exit"] == float(cli_json("simulate", "--json")["gamma_exit"])
    # Fields, a gun dict, a gun file and the settings.
    same_json(
        backlash.simulate({"zeta": 0.2}, e=-0.06, rtol=1e-10, t_end=0.3),
        cli_json("simulate", "--json", "--set", "zeta=0.2", "--set", "e=-0.06", "--rtol", "1e-10", "--t-end", "0.3"),
    )
    same_json(
        backlash.simulate(**{"recoil.model": "locked", "projectile_inertia": "none"}),
        cli_json("simulate", "--json", "--set", "recoil.model=locked", "--set", "projectile_inertia=none"),
    )
    gun = ROOT / "studies" / "guns" / "measured_recoil.json"
    same_json(backlash.simulate(gun), cli_json("simulate", "--json", "--gun", gun))


def test_series_is_the_command_lines(tmp_path: Path) -> None:
    cli("simulate", "--series", tmp_path / "s.csv", "--dt", "2e-4", "--set", "k=2e7")
    expected = pl.read_csv(tmp_path / "s.csv", schema_overrides={"p": pl.Float64, "psi": pl.Float64})
    got = backlash.series(dt=2e-4, k=2e7)
    assert got.columns == ["t", "gamma", "gamma_dot", "s", "v", "X", "V", "Mo", "p", "psi"]
    assert_frame_equal(got, expected, check_exact=True)


def test_a_charged_gun_gives_its_pressure_figures_and_series() -> None:
    gun = ROOT / "studies" / "guns" / "charge_14_7.json"
    py = backlash.simulate(gun)
    same_json(py, cli_json("simulate", "--json", "--gun", gun))
    # The reference charge's published figures (docs/model.md, section 11).
    assert abs(py["muzzle_velocity"] / 864.04778 - 1) < 1e-7
    assert abs(py["p_max"] / 3.2637870e8 - 1) < 1e-7
    assert abs(py["jump"] / 1.9912725e-3 - 1) < 1e-6
    s = backlash.series(gun, dt=1e-3, **{"pressure.interior_ballistics.charge_temperature": 253.15})
    bore = s.filter(pl.col("p").is_not_null())
    # Sampled in the bore only (t_g ≈ 12 ms): t = 0 … 12 ms, p from p0 = 30 MPa up.
    assert bore["t"].max() < 0.013 < s["t"].max()
    assert abs(bore["p"][0] - 30e6) < 1e-3 and bore["p"].max() > 2.5e8
    assert bore["psi"].is_sorted() and 0 < bore["psi"].min() < bore["psi"].max() <= 1


def read_folder(folder: Path) -> dict[str, pl.DataFrame]:
    return {p.name: pl.read_parquet(p) for p in sorted(folder.glob("*.parquet"))}


def test_run_writes_what_the_command_line_writes(tmp_path: Path, small_study: dict[str, Any]) -> None:
    study = write_json(tmp_path / "small.json", small_study)
    cli("run", study, "-o", tmp_path / "cli", "--quiet")
    results = backlash.run(study, out=tmp_path / "py", progress=False)
    assert results.path == tmp_path / "py" / "small"
    expected = read_folder(tmp_path / "cli" / "small")
    got = read_folder(tmp_path / "py" / "small")
    assert set(got) == set(expected) >= {"cases.parquet", "series.parquet", "expectations.parquet"}
    for name in expected:
        assert_frame_equal(got[name], expected[name], check_exact=True)
    assert sorted(p.name for p in (tmp_path / "py" / "small").iterdir()) == sorted(
        p.name for p in (tmp_path / "cli" / "small").iterdir()
    )
    # The returned tables are the written ones.
    assert_frame_equal(results.cases, expected["cases.parquet"], check_exact=True)
    assert results.series is not None and results.expectations is not None
    assert_frame_equal(results.series, expected["series.parquet"], check_exact=True)
    assert_frame_equal(results.expectations, expected["expectations.parquet"], check_exact=True)
    assert results.study == json.loads((tmp_path / "cli" / "small" / "study.json").read_text())


def test_run_in_memory_equals_the_written_tables(tmp_path: Path, small_study: dict[str, Any], monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.chdir(tmp_path)
    written = backlash.run(small_study, out=tmp_path / "out", progress=False)
    memory = backlash.run(small_study, progress=False)
    assert memory.path is None
    if os.access("/dev/shm", os.W_OK):
        assert str(memory.folder).startswith("/dev/shm/"), memory.folder
    assert_frame_equal(memory.cases, written.cases, check_exact=True)
    assert memory.series is not None and written.series is not None
    assert_frame_equal(memory.series, written.series, check_exact=True)
    assert memory.expectations is not None and written.expectations is not None
    assert_frame_equal(memory.expectations, written.expectations, check_exact=True)
    # Nothing was left in the working folder (the dict's file is removed)
    # besides the written run.
    assert sorted(p.name for p in tmp_path.iterdir()) == ["out"]
    private = memory.folder
    del memory
    import gc

    gc.collect()
    assert not private.exists()


def test_progress_callable_sees_every_case(tmp_path: Path, small_study: dict[str, Any]) -> None:
    seen: list[tuple[int, int]] = []
    backlash.run(small_study, progress=lambda done, total: seen.append((done, total)))
    assert seen and seen[-1] == (12, 12)
    assert all(total == 12 for _, total in seen)
    assert [d for d, _ in seen] == sorted(d for d, _ in seen)


def test_rank_stats_sensitivity_are_the_command_lines(tmp_path: Path, small_study: dict[str, Any], saltelli_study: dict[str, Any]) -> None:
    grid = backlash.run(write_json(tmp_path / "small.json", small_study), out=tmp_path / "o", progress=False)
    folder = tmp_path / "o" / "small"
    got = backlash.rank(grid, by="abs_max", group=("e",), agg="mean", per=("bore_moment",))
    expected = pl.DataFrame(cli_json("rank", folder, "--by", "abs_max", "--group", "e", "--agg", "mean", "--per", "bore_moment", "--json"))
    assert_frame_equal(got, expected, check_exact=True)
    assert_frame_equal(backlash.rank(folder, group=("e",)), pl.DataFrame(cli_json("rank", folder, "--group", "e", "--json")), check_exact=True)

    got = backlash.stats(grid, metric=["abs_max", "gamma_exit"], quantiles=[0.1, 0.9], limits=["abs_max<=6e-3"])
    expected = pl.DataFrame(
        cli_json("stats", folder, "--metric", "abs_max,gamma_exit", "--quantiles", "0.1,0.9", "--limit", "abs_max<=6e-3", "--json")
    )
    assert_frame_equal(got, expected, check_exact=True)
    got = backlash.stats(grid, metric="gamma_exit", confidence=0.9, range=10_000)
    expected = pl.DataFrame(cli_json("stats", folder, "--metric", "gamma_exit", "--confidence", "0.9", "--range", "10000", "--json"))
    assert_frame_equal(got, expected, check_exact=True)
    assert {"pe", "sd_lo", "sd_hi", "sd_at_range", "pe_at_range"} <= set(got.columns)

    sobol = backlash.run(write_json(tmp_path / "sobol.json", saltelli_study), out=tmp_path / "o", progress=False)
    got = backlash.sensitivity(sobol, metric="abs_max", bootstrap=200, seed=3, confidence=0.9)
    answer = cli_json(
        "sensitivity", tmp_path / "o" / "sobol_small", "--metric", "abs_max", "--bootstrap", "200", "--seed", "3", "--confidence", "0.9", "--json"
    )
    expected = pl.DataFrame(answer["rows"])
    assert_frame_equal(got, expected, check_exact=True)
    assert {"S1", "ST"} <= set(got.columns)


def test_boundary_is_the_command_lines(tmp_path: Path) -> None:
    study = {"name": "bnd", "grid": {"e": [0.015, 0.1], "d": [-0.3, 0.3]}}
    path = write_json(tmp_path / "bnd.json", study)
    expected = pl.DataFrame(cli_json("boundary", path, "--axis", "d", "--tol", "1e-3", "-o", tmp_path / "cli", "--json"))
    got = backlash.boundary(path, axis="d", tol=1e-3)
    assert_frame_equal(got, expected, check_exact=True)
    assert got.height > 0
    backlash.boundary(study, axis="d", tol=1e-3, out=tmp_path / "py")
    assert_frame_equal(
        pl.read_parquet(tmp_path / "py" / "bnd" / "boundary.parquet"),
        pl.read_parquet(tmp_path / "cli" / "bnd" / "boundary.parquet"),
        check_exact=True,
    )


def test_fit_is_the_command_lines(tmp_path: Path) -> None:
    fits = ROOT / "studies" / "fits"
    cli("fit", fits / "trial_3.json", "-o", tmp_path / "cli", "--json")
    result = backlash.fit(fits / "trial_3.json")
    expected = json.loads((tmp_path / "cli" / "trial_3" / "fit.json").read_text())
    same_json(result.fit, expected)
    same_json(result.fitted_gun, json.loads((tmp_path / "cli" / "trial_3" / "fitted_gun.json").read_text()))
    assert_frame_equal(result.residuals, pl.read_parquet(tmp_path / "cli" / "trial_3" / "residuals.parquet"), check_exact=True)
    assert result.path is None
    # The fit.json keys are attributes (besides the result's own names).
    for key in set(expected) - {"fit", "fitted_gun", "residuals", "path"}:
        same_json(getattr(result, key), expected[key])
    assert "params" in expected and result.params == expected["params"]
    # A dict whose CSV path is relative is read from the working folder.
    spec = json.loads((fits / "trial_3.json").read_text())
    for block in spec["data"]:
        if "csv" in block:
            block["csv"] = str(fits / block["csv"])
    spec.pop("$schema", None)
    same_json(backlash.fit(spec).fit["params"], expected["params"])


def test_optimize_is_the_command_lines(tmp_path: Path) -> None:
    spec = json.loads((ROOT / "studies" / "optimize_layout.json").read_text())
    spec.pop("$schema", None)
    spec["name"] = "opt_small"
    spec["uncertain"]["sample"]["n"] = 8
    spec["method"] = {"starts": 2, "seed": 1, "max_evaluations": 120}
    path = write_json(tmp_path / "opt.json", spec)
    cli("optimize", path, "-o", tmp_path / "cli", "--json")
    result = backlash.optimize(spec, out=tmp_path / "py")
    folder = tmp_path / "cli" / "opt_small"
    same_json(result.optimum, json.loads((folder / "optimum.json").read_text()))
    same_json(result.optimal_gun, json.loads((folder / "optimal_gun.json").read_text()))
    assert_frame_equal(result.history, pl.read_parquet(folder / "history.parquet"), check_exact=True)
    assert result.variables == result.optimum["variables"]
    assert result.path == tmp_path / "py" / "opt_small"


def test_plot_draws_the_command_lines_figure(tmp_path: Path, small_study: dict[str, Any]) -> None:
    results = backlash.run(write_json(tmp_path / "small.json", small_study), out=tmp_path / "o", progress=False)
    cli("plot", tmp_path / "o" / "small", "-o", tmp_path / "cli.svg")
    where = backlash.plot(results, tmp_path / "py.svg")
    assert where == tmp_path / "py.svg"
    assert (tmp_path / "py.svg").read_bytes() == (tmp_path / "cli.svg").read_bytes()
    assert b"<svg" in (tmp_path / "py.svg").read_bytes()[:400]
