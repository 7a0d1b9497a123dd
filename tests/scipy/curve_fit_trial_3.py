"""SciPy's curve_fit on the committed trial's fit (studies/fits/trial_3.json):
the same residuals (γ over the record, X + offset over its first 0.3 s,
the radar muzzle velocity, each over its σ), the model evaluated through
the backlash Python package at the fit file's tolerances, curve_fit's own
least squares (trf, 3-point differences) and its covariance (scaled by the
reduced χ², absolute_sigma=False). Writes tests/data/scipy/trial_3.json,
which tests/fit.rs compares with `backlash fit`. Not run by CI:

    pip install scipy ./python && python tests/scipy/curve_fit_trial_3.py
"""

import json
from pathlib import Path

import numpy as np
import polars as pl
import scipy
from scipy.optimize import curve_fit

import backlash

ROOT = Path(__file__).resolve().parents[2]
fit = json.loads((ROOT / "studies/fits/trial_3.json").read_text())
record = pl.read_csv(ROOT / "studies/fits/trial3.csv")
t = record["t"].to_numpy()
window = t <= 0.3
observed = np.concatenate([record["gamma"].to_numpy(), record["X"].to_numpy()[window], [713.4]])
sigma = np.concatenate([np.full(len(t), 2e-5), np.full(window.sum(), 1e-3), [1.5]])
sim = fit["simulation"]
dt = 5e-4


def model(_x: object, zeta: float, k: float, k_b: float, offset: float) -> np.ndarray:
    gun = {"bore_moment": "gas_momentum", "zeta": zeta, "k": k, "recoil": {"K_b": k_b}}
    s = backlash.series(gun, dt=dt, rtol=sim["rtol"], atol=sim["atol"], t_end=sim["t_end"])
    # The series samples i·dt, the record its printed decimals: equal to the
    # last bit or so (γ moves by γ̇·1e-19 over that).
    assert len(s) == len(t) and np.max(np.abs(s["t"].to_numpy() - t)) <= 1e-15, "the series' times are the record's"
    v0 = backlash.simulate(gun, rtol=sim["rtol"], atol=sim["atol"], t_end=sim["t_end"])["muzzle_velocity"]
    return np.concatenate([s["gamma"].to_numpy(), s["X"].to_numpy()[window] + offset, [v0]])


p0 = [0.1, 1.8e7, 2000.0, 0.0]
bounds = ([0.01, 1e7, 500.0, -np.inf], [0.5, 4e7, 8000.0, np.inf])
popt, pcov = curve_fit(
    model,
    None,
    observed,
    p0=p0,
    sigma=sigma,
    absolute_sigma=False,
    bounds=bounds,
    method="trf",
    jac="3-point",
    x_scale=[0.1, 1e7, 1000.0, 1e-3],
    ftol=1e-15,
    xtol=1e-15,
    gtol=1e-15,
    max_nfev=2000,
)
sd = np.sqrt(np.diag(pcov))
corr = pcov / np.outer(sd, sd)
chi2 = float(np.sum(((model(None, *popt) - observed) / sigma) ** 2))
out = {
    "source": f"scipy {scipy.__version__} curve_fit(method='trf', jac='3-point', absolute_sigma=False) by tests/scipy/curve_fit_trial_3.py",
    "params": ["zeta", "k", "recoil.K_b", "offset:recoil"],
    "estimate": popt.tolist(),
    "covariance": pcov.tolist(),
    "correlation": corr.tolist(),
    "chi2": chi2,
}
dest = ROOT / "tests/data/scipy/trial_3.json"
dest.parent.mkdir(parents=True, exist_ok=True)
dest.write_text(json.dumps(out, indent=2) + "\n")
print(json.dumps(out, indent=2))
