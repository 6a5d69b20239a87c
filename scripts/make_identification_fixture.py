#!/usr/bin/env python3
"""Independent oracle for the identification statistics (sesc-model.md, paper section 2.4).

For every least-squares system D·R = Y it computes, with numpy and statsmodels (not with the
project's code): the solution, cond(D), rank, σρ², the covariance, std, relative std, κ, t and the
two-sided p-values, and writes them to tests/fixtures/identification/oracle.json, which
tests/identification_oracle.rs compares with `sesc::identify::solve_least_squares` to 1e-9.

Systems: a few random ones (fixed seeds), plus every tests/fixtures/identification/system_*.json
(D and Y exported from the static postures of simulated calibration sessions by
`cargo run --example export_system`).

    pip install numpy scipy statsmodels
    python3 scripts/make_identification_fixture.py
"""
import glob
import json
import os

import numpy as np
import scipy
import statsmodels
import statsmodels.api as sm

HERE = os.path.dirname(os.path.abspath(__file__))
FIX = os.path.join(HERE, "..", "tests", "fixtures", "identification")


def oracle(name, d, y):
    d = np.asarray(d, dtype=float)
    y = np.asarray(y, dtype=float)
    r, c = d.shape
    fit = sm.OLS(y, d).fit()  # statsmodels: pinv-based OLS
    s = np.linalg.svd(d, compute_uv=False)
    rel = 100.0 * fit.bse / np.abs(fit.params)
    return {
        "name": name,
        "rows": r,
        "cols": c,
        "d": d.tolist(),
        "y": y.tolist(),
        "x": fit.params.tolist(),
        "condition_number": float(s.max() / s.min()),
        "rank": int(np.linalg.matrix_rank(d)),
        "sigma_rho_sq": float(fit.scale),  # ssr / (r - c)
        "covariance": fit.cov_params().tolist(),
        "std": fit.bse.tolist(),
        "relative_std_percent": rel.tolist(),
        "kappa": (rel / rel.min()).tolist(),
        "t": fit.tvalues.tolist(),
        "p": fit.pvalues.tolist(),
    }


def main():
    cases = []
    for seed, (r, c) in [(1, (80, 7)), (2, (82, 11)), (3, (24, 9)), (4, (16, 7))]:
        rng = np.random.default_rng(seed)
        d = rng.normal(size=(r, c))
        x = rng.normal(scale=0.05, size=c)
        x[-1] = 1e-4  # a parameter near zero: large κ, p > 0.01
        y = d @ x + rng.normal(scale=0.003, size=r)
        cases.append(oracle(f"random-{seed}-{r}x{c}", d, y))
    for path in sorted(glob.glob(os.path.join(FIX, "system_*.json"))):
        with open(path) as f:
            sys_ = json.load(f)
        cases.append(oracle(os.path.basename(path)[:-5], sys_["d"], sys_["y"]))
    out = {
        "generator": "scripts/make_identification_fixture.py",
        "numpy": np.__version__,
        "scipy": scipy.__version__,
        "statsmodels": statsmodels.__version__,
        "cases": cases,
    }
    with open(os.path.join(FIX, "oracle.json"), "w") as f:
        json.dump(out, f, indent=1)
        f.write("\n")
    print(f"wrote {len(cases)} cases to {os.path.join(FIX, 'oracle.json')}")


if __name__ == "__main__":
    main()
