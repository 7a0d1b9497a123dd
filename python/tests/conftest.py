"""Shared fixtures: the command line the package is compared with, and
small studies."""

from __future__ import annotations

import json
import os
import subprocess
from pathlib import Path
from typing import Any

import pytest

ROOT = Path(__file__).resolve().parents[2]


def cli_path() -> Path:
    """The `backlash` binary of this checkout (BACKLASH overrides it)."""
    path = Path(os.environ.get("BACKLASH", ROOT / "target" / "release" / "backlash"))
    if not path.exists():
        pytest.fail(f"no command line at {path}: run `cargo build --release` first (or set BACKLASH)")
    return path


def cli(*args: str, check: bool = True, cwd: Path | None = None) -> subprocess.CompletedProcess[str]:
    """Runs the command line; fails the test with its stderr if it fails."""
    done = subprocess.run([str(cli_path()), *map(str, args)], capture_output=True, text=True, cwd=cwd)
    if check and done.returncode != 0:
        pytest.fail(f"backlash {' '.join(map(str, args))} exited {done.returncode}:\n{done.stderr}")
    return done


def cli_json(*args: str, cwd: Path | None = None) -> Any:
    return json.loads(cli(*args, cwd=cwd).stdout)


@pytest.fixture
def small_study() -> dict[str, Any]:
    """A 2 × 3 × 2 grid with series and a claim: every table a run writes."""
    return {
        "name": "small",
        "grid": {"bore_moment": ["paper", "gas_momentum"], "k": [1.6e7, 1.8e7, 2.0e7], "e": [0.03, 0.06]},
        "set": {"d": 0.03},
        "series": {"dt": 1e-3},
        "expect": [
            {
                "id": "A",
                "claim": "amplitude decreases as stiffness increases",
                "check": {"relation": "decreasing", "metric": "abs_max", "axis": "k"},
                "per": ["bore_moment", "e"],
            }
        ],
    }


@pytest.fixture
def saltelli_study() -> dict[str, Any]:
    return {
        "name": "sobol_small",
        "sample": {
            "design": "saltelli",
            "n": 64,
            "seed": 7,
            "params": {"k": {"uniform": [1.6e7, 2.0e7]}, "zeta": {"uniform": [0.05, 0.2]}, "e": {"uniform": [0.01, 0.08]}},
        },
    }


def write_json(path: Path, value: Any) -> Path:
    path.write_text(json.dumps(value))
    return path
