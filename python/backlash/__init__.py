"""backlash: the backlash-angle vibration of a gun's elevating part during
firing, from Python.

Every function runs the engine's command of the same name in-process (the
numbers are the command line's), releases the GIL while cases are solved,
and returns plain dicts or polars DataFrames. A gun or a study is given as
a dict or as the path of a JSON file; options are keyword-only and named as
the command line's flags. See ``docs/guide/python.md``.
"""

from __future__ import annotations

import json
import os
import shutil
import sys
import tempfile
from collections.abc import Callable, Iterable, Mapping
from pathlib import Path
from typing import Any, TypeVar, Union

import polars as pl

from . import _backlash
from ._errors import BacklashError, CaseFailed, InputError

__all__ = [
    "BacklashError",
    "CaseFailed",
    "FitResult",
    "InputError",
    "OptimumResult",
    "Results",
    "__version__",
    "boundary",
    "fit",
    "gun",
    "optimize",
    "plot",
    "rank",
    "run",
    "sensitivity",
    "series",
    "simulate",
    "stats",
]

__version__: str = _backlash.version()

PathLike = Union[str, "os.PathLike[str]"]
Progress = Union[bool, Callable[[int, int], Any], None]

_SIM_DEFAULTS = {"rtol": 1e-8, "atol": 1e-12, "t_end": 0.5}


def _num(x: float) -> str:
    """A number as the command line reads it back exactly."""
    return repr(float(x))


def _sets(fields: Mapping[str, Any]) -> list[str]:
    out: list[str] = []
    for key, value in fields.items():
        out += ["--set", f"{key}={json.dumps(value)}"]
    return out


def _gun_args(gun: Mapping[str, Any] | PathLike | None, fields: Mapping[str, Any]) -> list[str]:
    """`--gun FILE` and `--set`s: a dict's fields are set one by one (a
    relative CSV path in it is read from the working folder, as the command
    line reads `--set`)."""
    args: list[str] = []
    if gun is None:
        pass
    elif isinstance(gun, Mapping):
        args += _sets(gun)
    elif isinstance(gun, (str, os.PathLike)):
        args += ["--gun", os.fspath(gun)]
    else:
        raise InputError(f"gun: expected a dict, a path or None, got {type(gun).__name__}", "gun")
    return args + _sets(fields)


def _sim_args(rtol: float, atol: float, t_end: float) -> list[str]:
    return ["--rtol", _num(rtol), "--atol", _num(atol), "--t-end", _num(t_end)]


class _Input:
    """A study, fit or optimisation file given as a dict or a path: a dict
    is written to a hidden file in the working folder (so that its relative
    paths mean what they would in a file there) and removed afterwards."""

    def __init__(self, what: str, value: Mapping[str, Any] | PathLike) -> None:
        self._temporary: str | None = None
        if isinstance(value, Mapping):
            fd, name = tempfile.mkstemp(prefix=f".backlash-{what}-", suffix=".json", dir=os.getcwd())
            with os.fdopen(fd, "w") as f:
                json.dump(value, f)
            self.path = name
            self._temporary = name
        elif isinstance(value, (str, os.PathLike)):
            self.path = os.fspath(value)
        else:
            raise InputError(f"{what}: expected a dict or a path, got {type(value).__name__}", what)

    def __enter__(self) -> str:
        return self.path

    def __exit__(self, kind: object, error: object, traceback: object) -> None:
        if self._temporary is not None:
            try:
                os.remove(self._temporary)
            except FileNotFoundError:
                pass
            # An error names the dict, not the file it was written to.
            if isinstance(error, BacklashError) and error.args:
                error.args = (str(error.args[0]).replace(self._temporary, "<dict>"),) + error.args[1:]


def _command(argv: list[str], progress: Callable[[int], Any] | None = None, allow_case_failure: bool = False) -> str:
    return _backlash.command([str(a) for a in argv], progress, allow_case_failure)


def _rows(text: str) -> pl.DataFrame:
    rows = json.loads(text)
    return pl.DataFrame(rows, infer_schema_length=None)


def _table(path: Path) -> pl.DataFrame | None:
    if not path.exists():
        return None
    return pl.DataFrame(_backlash.read_table(str(path)))


def gun(preset: str = "paper", file: PathLike | None = None, **fields: Any) -> dict[str, Any]:
    """The resolved gun: the preset, then the file's fields, then ``fields``
    (dotted keys for nested ones: ``gun(k=2e7, **{"recoil.K_b": 1500})``),
    validated, as ``backlash gun`` prints it."""
    if preset != "paper":
        raise InputError(f"preset: `{preset}` is not a preset; the presets are paper", "preset")
    argv = ["gun"] + (["--gun", os.fspath(file)] if file is not None else []) + _sets(fields)
    return json.loads(_command(argv))


def simulate(
    gun: Mapping[str, Any] | PathLike | None = None,
    *,
    rtol: float = 1e-8,
    atol: float = 1e-12,
    t_end: float = 0.5,
    **fields: Any,
) -> dict[str, Any]:
    """One firing case: its reductions in SI units (angles in rad), as
    ``backlash simulate --json`` prints them. ``gun`` is a dict of fields
    over the paper's preset, a gun file or None; ``fields`` override it.
    Raises CaseFailed when the case fails."""
    # The command's own functions after its flag parsing (which costs more
    # than a solve): the same numbers as `backlash simulate --json`.
    sets: list[tuple[str, str]] = []
    gun_file: str | None = None
    if isinstance(gun, Mapping):
        sets += [(k, json.dumps(v)) for k, v in gun.items()]
    elif isinstance(gun, (str, os.PathLike)):
        gun_file = os.fspath(gun)
    elif gun is not None:
        raise InputError(f"gun: expected a dict, a path or None, got {type(gun).__name__}", "gun")
    sets += [(k, json.dumps(v)) for k, v in fields.items()]
    return _backlash.simulate_dict(gun_file, sets, float(rtol), float(atol), float(t_end))


def series(
    gun: Mapping[str, Any] | PathLike | None = None,
    *,
    dt: float = 1e-4,
    rtol: float = 1e-8,
    atol: float = 1e-12,
    t_end: float = 0.5,
    **fields: Any,
) -> pl.DataFrame:
    """One case's time series every ``dt`` seconds from the integrator's
    dense output: t, gamma, gamma_dot, s, v, X, V, Mo, and the mean bore
    pressure p and the powders' burnt share psi (null after exit; psi null
    without a charge), SI units, as ``backlash simulate --series`` writes
    them."""
    folder = tempfile.mkdtemp(prefix="backlash-series-")
    try:
        path = os.path.join(folder, "series.csv")
        argv = ["simulate", "--series", path, "--dt", _num(dt)] + _sim_args(rtol, atol, t_end) + _gun_args(gun, fields)
        _command(argv)
        # p and psi are empty after exit (and psi throughout without a
        # charge): floats, not the strings an empty column would infer.
        return pl.read_csv(path, infer_schema_length=None, schema_overrides={"p": pl.Float64, "psi": pl.Float64})
    finally:
        shutil.rmtree(folder, ignore_errors=True)


class Results:
    """A study's results: its tables as polars DataFrames (``cases``,
    ``series``, ``expectations``, ``accuracy``; None when the study has
    none), its resolved study (``study``) and its folder (``path``; None for
    a run in memory, whose tables live in a private folder that goes with
    this object)."""

    cases: pl.DataFrame
    series: pl.DataFrame | None
    expectations: pl.DataFrame | None
    accuracy: pl.DataFrame | None
    study: dict[str, Any]
    path: Path | None

    def __init__(self, folder: PathLike, *, _keep: tempfile.TemporaryDirectory[str] | None = None) -> None:
        self._folder = Path(folder)
        self._keep = _keep
        self.path = None if _keep is not None else self._folder
        study = self._folder / "study.json"
        if not study.exists():
            raise InputError(f"`{self._folder}` is not a study's results folder (no study.json)", "results")
        self.study = json.loads(study.read_text())
        cases = _table(self._folder / "cases.parquet")
        if cases is None:
            raise InputError(f"`{self._folder}` has no cases.parquet", "results")
        self.cases = cases
        self.series = _table(self._folder / "series.parquet")
        self.expectations = _table(self._folder / "expectations.parquet")
        self.accuracy = _table(self._folder / "accuracy.parquet")

    @property
    def folder(self) -> Path:
        """Where the tables are (a private folder for a run in memory)."""
        return self._folder

    def __repr__(self) -> str:
        where = str(self.path) if self.path is not None else "in memory"
        return f"<backlash.Results {self.study.get('name', '?')}: {self.cases.height} cases, {where}>"


def _folder_of(results: Results | PathLike) -> str:
    if isinstance(results, Results):
        return str(results.folder)
    if isinstance(results, (str, os.PathLike)):
        return os.fspath(results)
    raise InputError(f"results: expected backlash.Results or a results folder, got {type(results).__name__}", "results")


def _in_notebook() -> bool:
    return "ipykernel" in sys.modules


def _progress(progress: Progress, total: int) -> tuple[Callable[[int], Any] | None, Callable[[], None]]:
    """The callback the engine calls with the cases done, and what closes it."""
    if progress is None:
        progress = sys.stderr.isatty() or _in_notebook()
    if progress is False:
        return None, lambda: None
    if progress is True:
        try:
            from tqdm.auto import tqdm  # type: ignore[import-untyped]
        except ImportError:
            return None, lambda: None
        bar = tqdm(total=total, unit="case", unit_scale=True)

        def update(done: int) -> None:
            bar.update(done - bar.n)

        return update, bar.close
    if callable(progress):
        user = progress
        return (lambda done: user(done, total)), lambda: None
    raise InputError(f"progress: expected True, False, None or a callable(done, total), got {progress!r}", "progress")


def _memory_folder(needs: float) -> str | None:
    """Where a run in memory keeps its tables: /dev/shm (memory, not disk)
    when it is there with room for the run twice over, else the system's
    temporary folder."""
    shm = "/dev/shm"
    try:
        free = shutil.disk_usage(shm).free
    except OSError:
        return None
    return shm if os.access(shm, os.W_OK) and free > 2 * needs + (64 << 20) else None


def run(
    study: Mapping[str, Any] | PathLike,
    *,
    out: PathLike | None = None,
    jobs: int | None = None,
    progress: Progress = None,
    resume: bool = False,
) -> Results:
    """Runs a study (a dict or a study file). With ``out``, its tables go to
    ``out/<name>/`` exactly as ``backlash run -o out`` writes them; with
    ``out=None`` the run keeps nothing on disk (its tables are read into
    memory and their private folder goes with the Results). ``progress``:
    a tqdm bar (True; by default in a terminal or notebook, when tqdm is
    installed), nothing (False) or a callable(done, total). Ctrl-C stops the
    run within a fraction of a second and raises KeyboardInterrupt; with
    ``out`` the folder is left for ``resume=True``."""
    keep: tempfile.TemporaryDirectory[str] | None = None
    with _Input("study", study) as path:
        name, total, needs = _backlash.study_info(path)
        if out is None:
            if resume:
                raise InputError("resume: a run in memory (out=None) has nothing to resume; give out", "resume")
            keep = tempfile.TemporaryDirectory(prefix="backlash-run-", dir=_memory_folder(needs))
            parent = keep.name
        else:
            parent = os.fspath(out)
        argv = ["run", path, "-o", parent, "--quiet"]
        if jobs is not None:
            argv += ["--jobs", str(int(jobs))]
        if resume:
            argv.append("--resume")
        callback, close = _progress(progress, total)
        try:
            _command(argv, callback, allow_case_failure=True)
        finally:
            close()
    return Results(os.path.join(parent, name), _keep=keep)


def rank(
    results: Results | PathLike,
    *,
    by: str | Iterable[str] = "abs_max",
    group: Iterable[str] = ("e", "d"),
    agg: str = "worst",
    per: Iterable[str] | None = None,
) -> pl.DataFrame:
    """Layouts ranked best first (``backlash rank --json``): ``by`` one or
    two metrics, ``group`` the layout axes, ``agg`` worst, mean or best over
    each layout's other cases, ``per`` axes ranked separately. Also writes
    ranking.parquet beside the results, as the command does."""
    by = by if isinstance(by, str) else ",".join(by)
    argv = ["rank", _folder_of(results), "--by", by, "--group", ",".join(group), "--agg", agg, "--json"]
    if per is not None:
        argv += ["--per", ",".join(per)]
    return _rows(_command(argv))


def sensitivity(
    results: Results | PathLike,
    *,
    metric: str | Iterable[str] | None = None,
    per: Iterable[str] | None = None,
    bootstrap: int = 1000,
    seed: int = 0,
    confidence: float = 0.95,
    second_order: bool = False,
) -> pl.DataFrame:
    """Sobol' indices of a saltelli sample (S1, ST with their half-widths)
    or Morris effects of a morris sample (``backlash sensitivity --json``'s
    rows), with bootstrap half-widths at ``confidence``. With
    ``second_order=True``, the second-order indices (the JSON's ``pairs``) of
    a saltelli sample drawn with them instead. Also writes
    sensitivity.parquet beside the results, as the command does."""
    argv = [
        "sensitivity",
        _folder_of(results),
        "--bootstrap",
        str(int(bootstrap)),
        "--seed",
        str(int(seed)),
        "--confidence",
        _num(confidence),
        "--json",
    ]
    if metric is not None:
        argv += ["--metric", metric if isinstance(metric, str) else ",".join(metric)]
    if per is not None:
        argv += ["--per", ",".join(per)]
    answer = json.loads(_command(argv))
    rows = answer.get("pairs", []) if second_order else answer.get("rows", [])
    return pl.DataFrame(rows, infer_schema_length=None)


def stats(
    results: Results | PathLike,
    *,
    metric: str | Iterable[str] | None = None,
    quantiles: Iterable[float] | None = None,
    limits: Iterable[str] | None = None,
    confidence: float | None = None,
    range: float | None = None,
) -> pl.DataFrame:
    """The spread of a study's results (``backlash stats --json``): moments,
    σ with its interval and the probable error ``pe`` (at ``confidence``,
    default 0.95), with ``range`` (m) σ and PE in metres at that range for
    the angle metrics, quantiles, and the share of cases breaking each limit
    (``"abs_max<=2e-3"``)."""
    argv = ["stats", _folder_of(results), "--json"]
    if metric is not None:
        argv += ["--metric", metric if isinstance(metric, str) else ",".join(metric)]
    if quantiles is not None:
        argv += ["--quantiles", ",".join(_num(q) for q in quantiles)]
    if confidence is not None:
        argv += [f"--confidence={_num(confidence)}"]
    if range is not None:
        argv += [f"--range={_num(range)}"]
    for limit in limits or ():
        argv += ["--limit", limit]
    return _rows(_command(argv))


def boundary(
    study: Mapping[str, Any] | PathLike,
    *,
    axis: str,
    metric: str = "initial_direction",
    level: float | None = None,
    tol: float | None = None,
    out: PathLike | None = None,
    jobs: int | None = None,
) -> pl.DataFrame:
    """Where along the grid axis ``axis`` the metric changes (its crossing
    of ``level`` for a continuous one), bracketed to ``tol``
    (``backlash boundary --json``); boundary.parquet goes to ``out/<name>/``
    (nowhere when out is None)."""
    keep = tempfile.TemporaryDirectory(prefix="backlash-boundary-") if out is None else None
    parent = keep.name if keep is not None else os.fspath(out)  # type: ignore[arg-type]
    try:
        with _Input("study", study) as path:
            argv = ["boundary", path, "--axis", axis, "--metric", metric, "-o", parent, "--json"]
            if level is not None:
                argv += ["--level", _num(level)]
            if tol is not None:
                argv += ["--tol", _num(tol)]
            if jobs is not None:
                argv += ["--jobs", str(int(jobs))]
            return _rows(_command(argv))
    finally:
        if keep is not None:
            keep.cleanup()


class _Record:
    """A command's JSON record (``_record``) whose keys read as attributes,
    beside the result's own."""

    _record: dict[str, Any]

    def __getattr__(self, name: str) -> Any:
        record = self.__dict__.get("_record", {})
        if name in record:
            return record[name]
        raise AttributeError(name)

    def __repr__(self) -> str:
        return f"<backlash.{type(self).__name__} {self._record.get('name', '?')}>"


class FitResult(_Record):
    """A calibration's outcome: ``fit`` (the fit.json object: estimates,
    standard errors, intervals, covariance, identifiability; its keys are
    attributes too), ``fitted_gun`` (the gun with the fitted fields),
    ``residuals`` (a DataFrame) and the folder ``path`` (None when not
    kept)."""

    def __init__(self, folder: Path, keep: bool) -> None:
        self.fit: dict[str, Any] = json.loads((folder / "fit.json").read_text())
        self._record = self.fit
        self.fitted_gun: dict[str, Any] = json.loads((folder / "fitted_gun.json").read_text())
        residuals = _table(folder / "residuals.parquet")
        self.residuals: pl.DataFrame = residuals if residuals is not None else pl.DataFrame()
        self.path: Path | None = folder if keep else None


class OptimumResult(_Record):
    """An optimisation's outcome: ``optimum`` (the optimum.json object; its
    keys are attributes too), ``optimal_gun``, ``history`` (a DataFrame of
    every design evaluated) and the folder ``path`` (None when not kept)."""

    def __init__(self, folder: Path, keep: bool) -> None:
        self.optimum: dict[str, Any] = json.loads((folder / "optimum.json").read_text())
        self._record = self.optimum
        self.optimal_gun: dict[str, Any] = json.loads((folder / "optimal_gun.json").read_text())
        history = _table(folder / "history.parquet")
        self.history: pl.DataFrame = history if history is not None else pl.DataFrame()
        self.path: Path | None = folder if keep else None


_R = TypeVar("_R", bound=_Record)


def _solve_file(
    command: str,
    value: Mapping[str, Any] | PathLike,
    extra: list[str],
    out: PathLike | None,
    jobs: int | None,
    result: Callable[[Path, bool], _R],
) -> _R:
    """Runs `fit` or `optimize` on a file or dict into ``out`` (a private
    folder, removed after its outputs are read, when None)."""
    keep = tempfile.TemporaryDirectory(prefix=f"backlash-{command}-") if out is None else None
    parent = keep.name if keep is not None else os.fspath(out)  # type: ignore[arg-type]
    try:
        with _Input(command, value) as path:
            name = _backlash.file_name(command, path)
            argv = [command, path, "-o", parent, "--json"] + extra
            if jobs is not None:
                argv += ["--jobs", str(int(jobs))]
            _command(argv, allow_case_failure=True)
        return result(Path(parent) / name, keep is None)
    finally:
        if keep is not None:
            keep.cleanup()


def fit(
    fit_file_or_dict: Mapping[str, Any] | PathLike,
    *,
    profile: bool = False,
    out: PathLike | None = None,
    jobs: int | None = None,
) -> FitResult:
    """Calibrates a gun to firing-trial records (``backlash fit``); with
    ``profile``, profile-likelihood intervals too. Outputs go to
    ``out/<name>/`` (nowhere when out is None)."""
    return _solve_file("fit", fit_file_or_dict, ["--profile"] if profile else [], out, jobs, FitResult)


def optimize(
    file_or_dict: Mapping[str, Any] | PathLike,
    *,
    out: PathLike | None = None,
    jobs: int | None = None,
) -> OptimumResult:
    """The best design within constraints over tolerances (``backlash
    optimize``). Outputs go to ``out/<name>/`` (nowhere when out is None)."""
    return _solve_file("optimize", file_or_dict, [], out, jobs, OptimumResult)


def plot(
    results: Results | PathLike,
    path: PathLike | None = None,
    *,
    color: str | None = None,
    panel: str | None = None,
    map: str | Iterable[str] | None = None,
    metric: str | None = None,
    agg: str | None = None,
) -> Path:
    """Draws the command line's figure of a study's results (``backlash
    plot``): γ(t) curves, or with ``map=("e", "d")`` a regime map of
    ``metric``. Written to ``path`` (.svg or .png; by default beside the
    results); returns where."""
    folder = _folder_of(results)
    argv = ["plot", folder]
    if path is not None:
        argv += ["-o", os.fspath(path)]
    if color is not None:
        argv += ["--color", color]
    if panel is not None:
        argv += ["--panel", panel]
    if map is not None:
        argv += ["--map", map if isinstance(map, str) else ",".join(map)]
    if metric is not None:
        argv += ["--metric", metric]
    if agg is not None:
        argv += ["--agg", agg]
    printed = _command(argv)
    if path is not None:
        return Path(path)
    # The command says where it wrote: the last path it printed.
    for word in reversed(printed.split()):
        if word.endswith((".svg", ".png")):
            return Path(word)
    return Path(folder) / "plot.svg"
