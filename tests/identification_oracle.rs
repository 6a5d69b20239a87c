//! The identification statistics against an independent computation (numpy + statsmodels,
//! `scripts/make_identification_fixture.py`), to 1e-9 relative.

use nalgebra::{DMatrix, DVector};
use serde::Deserialize;
use sesc::identify::{augmented_system, solve_least_squares, LeastSquares, ParameterPrior};

#[derive(Deserialize)]
struct Oracle {
    cases: Vec<Case>,
}

#[derive(Deserialize)]
struct Case {
    name: String,
    rows: usize,
    cols: usize,
    d: Vec<Vec<f64>>,
    y: Vec<f64>,
    rank: usize,
    #[serde(flatten)]
    expected: Expected,
}

/// What numpy/statsmodels computed for a fit: the same fields in both fixtures (κ only in the
/// unweighted one).
#[derive(Deserialize)]
struct Expected {
    x: Vec<f64>,
    condition_number: f64,
    sigma_rho_sq: f64,
    covariance: Vec<Vec<f64>>,
    std: Vec<f64>,
    relative_std_percent: Vec<f64>,
    #[serde(default)]
    kappa: Option<Vec<f64>>,
    t: Vec<f64>,
    p: Vec<f64>,
}

/// `tests/fixtures/identification/NAME`, parsed.
fn fixture<T: serde::de::DeserializeOwned>(name: &str) -> T {
    let path = format!("tests/fixtures/identification/{name}");
    let text = std::fs::read_to_string(&path).unwrap_or_else(|e| panic!("{path}: {e}"));
    serde_json::from_str(&text).unwrap_or_else(|e| panic!("{path}: {e}"))
}

/// A case's D (rows × cols, row by row) and y as nalgebra values.
fn system(rows: usize, cols: usize, d: &[Vec<f64>], y: &[f64]) -> (DMatrix<f64>, DVector<f64>) {
    (
        DMatrix::from_fn(rows, cols, |i, j| d[i][j]),
        DVector::from_column_slice(y),
    )
}

fn close(what: &str, case: &str, got: f64, want: f64, rel: f64) {
    let tol = rel * want.abs().max(1e-300);
    assert!(
        (got - want).abs() <= tol,
        "{case}: {what}: got {got:e}, numpy/statsmodels {want:e} (diff {:e})",
        (got - want).abs()
    );
}

/// `ls` against `want`, every statistic to 1e-9 relative (p-values to `p_rel`); covariance
/// entries near zero compared against the diagonal's scale.
fn assert_fit_equals(case: &str, ls: &LeastSquares, want: &Expected, p_rel: f64) {
    let n = want.x.len();
    close(
        "cond",
        case,
        ls.condition_number,
        want.condition_number,
        1e-9,
    );
    close("σρ²", case, ls.sigma_rho_sq, want.sigma_rho_sq, 1e-9);
    for j in 0..n {
        close(&format!("R[{j}]"), case, ls.x[j], want.x[j], 1e-9);
        close(&format!("std[{j}]"), case, ls.std[j], want.std[j], 1e-9);
        close(
            &format!("rel std[{j}]"),
            case,
            ls.relative_std_percent[j],
            want.relative_std_percent[j],
            1e-9,
        );
        if let Some(kappa) = &want.kappa {
            close(&format!("κ[{j}]"), case, ls.kappa[j], kappa[j], 1e-9);
        }
        close(&format!("t[{j}]"), case, ls.t[j], want.t[j], 1e-9);
        close(&format!("p[{j}]"), case, ls.p[j], want.p[j], p_rel);
        for k in 0..n {
            let scale = (want.covariance[j][j] * want.covariance[k][k]).sqrt();
            assert!(
                (ls.covariance[(j, k)] - want.covariance[j][k]).abs() <= 1e-9 * scale,
                "{case}: cov[{j},{k}] {} vs {}",
                ls.covariance[(j, k)],
                want.covariance[j][k]
            );
        }
    }
}

#[test]
fn statistics_equal_numpy_and_statsmodels() {
    let oracle: Oracle = fixture("oracle.json");
    assert!(oracle.cases.len() >= 4);
    for c in &oracle.cases {
        let (d, y) = system(c.rows, c.cols, &c.d, &c.y);
        let ls = solve_least_squares(&d, &y).unwrap();
        assert_eq!(ls.rank, c.rank, "{}", c.name);
        assert_eq!(ls.degrees_of_freedom, c.rows - c.cols);
        assert!(
            c.expected.kappa.is_some(),
            "{}: the fixture gives κ",
            c.name
        );
        assert_eq!(c.expected.x.len(), c.cols, "{}", c.name);
        assert_fit_equals(&c.name, &ls, &c.expected, 1e-9);
    }
}

#[derive(Deserialize)]
struct WlsOracle {
    cases: Vec<WlsCase>,
}

#[derive(Deserialize)]
struct WlsCase {
    name: String,
    rows: usize,
    cols: usize,
    d: Vec<Vec<f64>>,
    y: Vec<f64>,
    posture_weights: Vec<f64>,
    prior_mean: Vec<f64>,
    prior_sd: Vec<f64>,
    sigma: f64,
    df_resid: f64,
    #[serde(flatten)]
    expected: Expected,
}

/// The weighted fit with a prior (the MAP + Huber estimator's last step) against statsmodels
/// WLS on the same augmented rows, which applies the weights itself.
#[test]
fn weighted_prior_fit_equals_statsmodels_wls() {
    let oracle: WlsOracle = fixture("wls.json");
    assert!(oracle.cases.len() >= 3);
    for c in &oracle.cases {
        let (d, y) = system(c.rows, c.cols, &c.d, &c.y);
        let prior = ParameterPrior {
            mean_m: c.prior_mean.clone(),
            sd_m: c.prior_sd.clone(),
        };
        let system = augmented_system(&d, &y, &c.posture_weights, Some((&prior, c.sigma)));
        let ls = solve_least_squares(&system.d, &system.y).unwrap();
        assert_eq!(ls.degrees_of_freedom as f64, c.df_resid, "{}", c.name);
        assert_eq!(c.expected.x.len(), c.cols, "{}", c.name);
        assert_fit_equals(&c.name, &ls, &c.expected, 1e-8);
    }
}
