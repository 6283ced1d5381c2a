//! Base (identifiable) parameters of a chain, computed numerically at start-up.
//!
//! The standard parameters `pi` (10 per body) are not all identifiable: some columns of the
//! regressor are zero or combinations of others for every state. Stack the Slotine-Li regressor
//! `Y(q, qd, v, a)` over random states into `W`, walk its columns in order and keep a column
//! when it is not (to a relative tolerance) in the span of the kept ones (Gram-Schmidt twice).
//! With the kept columns `W1` and the others `W2 = W1 K` (least squares, exact up to rounding),
//! `Y pi = Y1 beta` with the base parameters `beta = pi1 + K pi2`: the Gautier-Khalil numerical
//! method, with the earliest columns as the independent set.

use nalgebra::{DMatrix, DVector};

use super::{Chain, BODY_PARAMETERS};

/// Random states stacked into the identification matrix.
const STATES: usize = 200;

/// A column whose part outside the span of the kept columns is below this fraction of its norm
/// is dependent.
const RELATIVE_TOLERANCE: f64 = 1e-8;

/// A column below this fraction of the largest column's norm is zero.
const ZERO_COLUMN: f64 = 1e-10;

/// The base parameters of a chain.
#[derive(Debug, Clone, PartialEq)]
pub struct BaseParameters {
    /// The standard parameter (column of `Y`) behind each base parameter, in order.
    pub independent: Vec<usize>,
    /// `beta = B pi` (base count x 10 dof).
    pub combination: DMatrix<f64>,
}

impl BaseParameters {
    /// The base parameters of `chain` (its kinematics only; its inertias are not used).
    pub fn of(chain: &Chain) -> Self {
        let n = chain.dof();
        let cols = BODY_PARAMETERS * n;
        let mut w = DMatrix::zeros(STATES * n, cols);
        let mut y = DMatrix::zeros(n, cols);
        let mut rng = SplitMix64(0x9e37_79b9_7f4a_7c15);
        let mut sample = |scale: f64| (rng.next_unit() * 2.0 - 1.0) * scale;
        let (mut q, mut qd, mut v, mut a) =
            (vec![0.0; n], vec![0.0; n], vec![0.0; n], vec![0.0; n]);
        for s in 0..STATES {
            for j in 0..n {
                q[j] = sample(std::f64::consts::PI);
                qd[j] = sample(2.0);
                v[j] = sample(2.0);
                a[j] = sample(2.0);
            }
            chain.regressor_into(&q, &qd, &v, &a, &mut y);
            w.view_mut((s * n, 0), (n, cols)).copy_from(&y);
        }
        Self::from_stacked(&w)
    }

    fn from_stacked(w: &DMatrix<f64>) -> Self {
        let cols = w.ncols();
        let mut basis: Vec<DVector<f64>> = Vec::new();
        let mut independent = Vec::new();
        // Columns that are zero up to rounding (e.g. `m c_z` of a body turning about its own z):
        // their noise must not count as independent.
        let largest = (0..cols).map(|c| w.column(c).norm()).fold(0.0, f64::max);
        for c in 0..cols {
            let col = w.column(c).into_owned();
            let norm = col.norm();
            if norm <= ZERO_COLUMN * largest {
                continue;
            }
            let mut r = col;
            for _ in 0..2 {
                for b in &basis {
                    let d = b.dot(&r);
                    r -= b * d;
                }
            }
            let rn = r.norm();
            if rn > RELATIVE_TOLERANCE * norm {
                basis.push(r / rn);
                independent.push(c);
            }
        }
        let nb = independent.len();
        let w1 = DMatrix::from_fn(w.nrows(), nb, |i, k| w[(i, independent[k])]);
        let qr = w1.qr();
        let (q1, r1) = (qr.q(), qr.r());
        // beta = pi1 + K pi2, with W1 K = W (for every column: K of a kept column is its unit).
        let rhs = q1.transpose() * w;
        let k = r1
            .solve_upper_triangular(&rhs)
            .expect("the kept columns are independent");
        let mut combination = k;
        for (row, &c) in independent.iter().enumerate() {
            for col in 0..cols {
                if col == c {
                    combination[(row, col)] = 1.0;
                } else if independent.contains(&col) || combination[(row, col)].abs() < 1e-10 {
                    combination[(row, col)] = 0.0;
                }
            }
        }
        Self {
            independent,
            combination,
        }
    }

    /// Number of base parameters.
    pub fn count(&self) -> usize {
        self.independent.len()
    }

    /// `beta = B pi`.
    pub fn from_standard(&self, pi: &[f64]) -> Vec<f64> {
        (&self.combination * DVector::from_column_slice(pi))
            .iter()
            .copied()
            .collect()
    }

    /// Each base parameter as a combination of the named standard ones, e.g.
    /// `I_zz[1] + 0.425 m c_x[2]`.
    pub fn describe(&self, standard_names: &[String]) -> Vec<String> {
        (0..self.count())
            .map(|row| {
                let mut terms = Vec::new();
                for (col, name) in standard_names.iter().enumerate() {
                    let k = self.combination[(row, col)];
                    if k == 0.0 {
                        continue;
                    }
                    let term = if k == 1.0 {
                        name.clone()
                    } else {
                        format!("{k:.6} {name}")
                    };
                    terms.push(term);
                }
                terms.join(" + ").replace("+ -", "- ")
            })
            .collect()
    }
}

/// A small deterministic generator for the identification states (no dependency, same states
/// on every machine).
struct SplitMix64(u64);

impl SplitMix64 {
    fn next_unit(&mut self) -> f64 {
        self.0 = self.0.wrapping_add(0x9e37_79b9_7f4a_7c15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
        z ^= z >> 31;
        (z >> 11) as f64 / (1u64 << 53) as f64
    }
}
