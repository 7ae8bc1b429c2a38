"""Accuracy of the static-session calibration on seeded simulated sessions (not a timing).

For each scenario (the paper's Table 2 values per axis, white noise 0.5/0.75/1 m, exact
discretisation) and each seed, fits every axis and prints ``name: value`` lines:

* ``<scenario>_beta_rel_err_mean`` / ``_sd``: (fitted - true) / true over all axis fits;
  ``_beta_within_15pct``: the fraction within 15 %; likewise ``sigma_u`` with 8 %;
* ``<scenario>_beta_1e_rel_err_sd``: the peer, the 1/e-crossing estimate of beta, and
  ``<scenario>_fit_over_1e_sd``: the fit's spread over the peer's;
* ``<scenario>_beta_ci_coverage`` / ``_sigma_u_ci_coverage``: how often the 95 % interval
  holds the truth, and ``_beta_ci_halfwidth_over_sd``: the interval's mean half-width in ln
  beta / 1.96 against the observed spread of ln beta (1 = honest);
* ``<scenario>_fpe_knee_2``: the fraction of axes whose FPE knee is at 2 (automatic period).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))

from gm_series import TABLE2, gm_series

from markovgps.core.calibration import calibrate_axis

WHITE = (0.5, 0.75, 1.0)
SCENARIOS = {
    "day": (86_400, 0.0, 0),  # epochs, random dropout fraction, 10-minute outages
    "day_gappy": (86_400, 0.1, 6),
    "six_hours": (6 * 3600, 0.0, 0),
}


def run(name: str, seeds: int) -> None:
    """Fit ``seeds`` x 3 axes of one scenario and print its lines."""
    epochs, dropout, outages = SCENARIOS[name]
    rng = np.random.default_rng(12345)
    rows = []
    for _ in range(seeds):
        for axis, white in enumerate(WHITE):
            beta, sigma_u = TABLE2[axis]
            y = gm_series(rng, epochs, beta, sigma_u, white_sigma_m=white)
            valid = rng.random(epochs) >= dropout
            for start in rng.choice(epochs - 600, outages, replace=False):
                valid[start : start + 600] = False
            y = np.where(valid, y - y[valid].mean(), np.nan)
            fit = calibrate_axis("a", y, valid, 1.0)
            gm = fit.gm
            rows.append(
                (
                    gm.beta_per_s / beta - 1.0,
                    gm.sigma_u_m / sigma_u - 1.0,
                    (gm.beta_1e_per_s or np.nan) / beta - 1.0,
                    gm.beta_ci_per_s[0] <= beta <= gm.beta_ci_per_s[1],
                    gm.sigma_u_ci_m[0] <= sigma_u <= gm.sigma_u_ci_m[1],
                    np.log(gm.beta_ci_per_s[1] / gm.beta_per_s) / 1.96,
                    np.log(gm.beta_per_s / beta),
                    fit.fpe_knee_order == 2,
                )
            )
    a = np.array(rows, dtype=np.float64)
    print(f"{name}_axis_fits: {a.shape[0]}")
    print(f"{name}_beta_rel_err_mean: {a[:, 0].mean():.4f}")
    print(f"{name}_beta_rel_err_sd: {a[:, 0].std():.4f}")
    print(f"{name}_beta_within_15pct: {np.mean(np.abs(a[:, 0]) <= 0.15):.3f}")
    print(f"{name}_sigma_u_rel_err_mean: {a[:, 1].mean():.4f}")
    print(f"{name}_sigma_u_rel_err_sd: {a[:, 1].std():.4f}")
    print(f"{name}_sigma_u_within_8pct: {np.mean(np.abs(a[:, 1]) <= 0.08):.3f}")
    print(f"{name}_beta_1e_rel_err_sd: {np.nanstd(a[:, 2]):.4f}")
    print(f"{name}_fit_over_1e_sd: {a[:, 0].std() / np.nanstd(a[:, 2]):.2f}")
    print(f"{name}_beta_ci_coverage: {a[:, 3].mean():.3f}")
    print(f"{name}_sigma_u_ci_coverage: {a[:, 4].mean():.3f}")
    print(f"{name}_beta_ci_halfwidth_over_sd: {a[:, 5].mean() / a[:, 6].std():.2f}")
    print(f"{name}_fpe_knee_2: {a[:, 7].mean():.3f}")


def main() -> None:
    """Parse the options and run the scenarios."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=int, default=100)
    parser.add_argument("--scenario", choices=sorted(SCENARIOS), action="append")
    args = parser.parse_args()
    for name in args.scenario or list(SCENARIOS):
        run(name, args.seeds)


if __name__ == "__main__":
    main()
