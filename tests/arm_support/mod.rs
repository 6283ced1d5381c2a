//! The Pinocchio golden data of `tests/fixtures/arms/` for the URDFs of `config/arms/` (fields:
//! scripts/golden/README.md), read once here for every test that checks a URDF model against it,
//! and the comparison they share.

use std::path::PathBuf;

use serde::Deserialize;

/// One arm's golden file.
#[derive(Deserialize)]
pub struct Golden {
    /// The URDF's path relative to the repository root (`config/arms/<stem>.urdf`).
    pub urdf: String,
    /// Gravity in the root frame [m/s^2].
    pub gravity: [f64; 3],
    /// The movable joints in Pinocchio's order.
    pub joints: Vec<String>,
    /// pi, 10 per body.
    pub parameters: Vec<f64>,
    /// The regressor's numerical rank.
    pub base_parameter_count: Count,
    /// Random states and their results.
    pub states: Vec<GoldenState>,
    /// Energies of the first states.
    pub energy: Vec<EnergyState>,
}

/// `base_parameter_count`.
#[derive(Deserialize)]
pub struct Count {
    /// The rank.
    pub count: usize,
}

/// One random state and what Pinocchio computes there.
#[derive(Deserialize)]
#[allow(non_snake_case)]
pub struct GoldenState {
    pub q: Vec<f64>,
    pub qd: Vec<f64>,
    pub qdd: Vec<f64>,
    pub v: Vec<f64>,
    pub a: Vec<f64>,
    pub tau: Vec<f64>,
    pub M: Vec<Vec<f64>>,
    pub g: Vec<f64>,
    pub C: Vec<Vec<f64>>,
    pub Y: Vec<Vec<f64>>,
    pub Y_ref_times_pi: Vec<f64>,
    pub Y_sl: Vec<Vec<f64>>,
}

/// Kinetic and potential energy at a state.
#[derive(Deserialize)]
pub struct EnergyState {
    pub q: Vec<f64>,
    pub qd: Vec<f64>,
    pub kinetic: f64,
    pub potential: f64,
}

/// `config/arms`: the shipped URDFs.
pub fn arms_dir() -> PathBuf {
    repo_dir().join("config/arms")
}

/// The repository root (what a golden file's `urdf` is relative to).
pub fn repo_dir() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

/// The golden file of `stem` (`ur5_robot`, `panda_arm`, `two_link_paper`).
pub fn golden(stem: &str) -> Golden {
    let path = repo_dir()
        .join("tests/fixtures/arms")
        .join(format!("{stem}.golden.json"));
    serde_json::from_str(&std::fs::read_to_string(&path).unwrap()).unwrap()
}

/// `|x - y| <= tol * max(1, |y|)` entry by entry.
pub fn close(what: &str, x: &[f64], y: &[f64], tol: f64) {
    assert_eq!(x.len(), y.len(), "{what}: lengths");
    for (i, (a, b)) in x.iter().zip(y).enumerate() {
        assert!(
            (a - b).abs() <= tol * b.abs().max(1.0),
            "{what}[{i}]: {a} vs {b} (diff {:e})",
            (a - b).abs()
        );
    }
}

/// A matrix given as rows, flattened row by row.
pub fn flat(m: &[Vec<f64>]) -> Vec<f64> {
    m.iter().flatten().copied().collect()
}
