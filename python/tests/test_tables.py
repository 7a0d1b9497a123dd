"""The tables reach polars, pandas, pyarrow and DuckDB through the Arrow
PyCapsule interface, and polars and pyarrow take their buffers without a
copy."""

from __future__ import annotations

from pathlib import Path

import duckdb
import numpy as np
import pandas as pd
import polars as pl
import pyarrow as pa
import pytest
from conftest import ROOT
from polars.testing import assert_frame_equal

import backlash
from backlash import _backlash

CASES = ROOT / "results" / "fig4_e" / "cases.parquet"


@pytest.fixture
def table() -> _backlash.Table:
    return _backlash.read_table(str(CASES))


def test_polars_takes_the_buffers_without_a_copy(table: _backlash.Table) -> None:
    address = table.buffer_address("abs_max")
    df = pl.DataFrame(table)
    # A view of polars' own buffer (to_numpy refuses when it would copy).
    view = df["abs_max"].to_numpy(allow_copy=False)
    assert view.ctypes.data == address and len(view) == table.height
    assert_frame_equal(df, pl.read_parquet(CASES), check_exact=True)


def test_pyarrow_takes_the_buffers_without_a_copy(table: _backlash.Table) -> None:
    address = table.buffer_address("abs_max")
    t = pa.table(table)
    chunks = t.column("abs_max").chunks
    assert len(chunks) == 1
    assert chunks[0].buffers()[1].address == address
    assert t.num_rows == table.height
    # Equal to the file's table (NaN columns, such as psi_exit without a
    # charge, compared as equal: pyarrow's equals would not).
    assert t.schema.equals(pa.table(pl.read_parquet(CASES)).schema)
    assert_frame_equal(pl.from_arrow(t), pl.read_parquet(CASES))


def test_a_results_table_is_the_stream_it_came_from() -> None:
    # backlash.Results hands the stream to polars: the DataFrame's buffer
    # is the engine's.
    results_cases = pl.DataFrame(_backlash.read_table(str(CASES)))
    assert_frame_equal(results_cases, backlash.Results(CASES.parent).cases, check_exact=True)


def test_pandas_and_duckdb_read_the_tables(table: _backlash.Table) -> None:
    expected = pl.read_parquet(CASES)
    frame = pd.DataFrame.from_arrow(table)
    assert list(frame.columns) == expected.columns
    np.testing.assert_array_equal(frame["abs_max"].to_numpy(), expected["abs_max"].to_numpy())
    cases = table  # DuckDB finds the stream by its variable's name
    [rows] = duckdb.sql("select count(*), sum(abs_max), max(gamma_exit) from cases").fetchall()
    assert rows[0] == expected.height
    assert rows[1] == pytest.approx(expected["abs_max"].sum(), rel=1e-15)
    assert rows[2] == expected["gamma_exit"].max()


def test_every_column_type_crosses(tmp_path: Path) -> None:
    # Strings, integers, floats and booleans of every table kind.
    for path in [CASES, ROOT / "results" / "fig4_e" / "series.parquet", *ROOT.glob("results/*/expectations.parquet")]:
        expected = pl.read_parquet(path)
        got = pl.DataFrame(_backlash.read_table(str(path)))
        assert_frame_equal(got, expected, check_exact=True)
        assert pa.table(_backlash.read_table(str(path))).schema.names == expected.columns
