//! Per-joint periodic desired trajectories: sequences of periodic segments with start times.
//!
//! Each segment has an analytic `q`, `qd`, `qdd` and a period. The paper's three shapes are
//! expressible, and users define their own periodic trajectories as Fourier series in config.

use serde::{Deserialize, Serialize};

/// The shape of one periodic segment, as written in config (`shape = "..."` selects the variant).
///
/// Segment-local time `tau = t - start_s` is used, so a segment always starts at phase 0.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "shape", rename_all = "kebab-case", deny_unknown_fields)]
pub enum ShapeSpec {
    /// The paper's `q_d1(tau) = sin(sin(pi tau / 2)) - sin(pi tau) / 2` [rad], period 4 s.
    PaperQ1,
    /// The paper's `q_d2(tau) = pi/3 (sin(2 pi tau / 3) - sin(4 pi tau / 3) / 2)` [rad], period 3 s.
    PaperQ2,
    /// The paper's `q_d3(tau) = pi/sqrt(27) (2 sin(pi tau / 2) - sin(pi tau))` [rad], period 4 s.
    PaperQ3,
    /// `q(tau) = offset + sum_k cos[k-1] cos(k w tau) + sin[k-1] sin(k w tau)` [rad], `w = 2 pi / period_s`.
    Fourier {
        /// Constant term [rad].
        #[serde(default)]
        offset: f64,
        /// Cosine coefficients for harmonics 1, 2, ... [rad].
        #[serde(default)]
        cos: Vec<f64>,
        /// Sine coefficients for harmonics 1, 2, ... [rad].
        #[serde(default)]
        sin: Vec<f64>,
    },
}

/// One periodic segment of a joint's trajectory, as written in config.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SegmentSpec {
    /// When the segment starts [s]; it runs until the next segment's start (the last one forever).
    pub start_s: f64,
    /// The segment's period [s]; must be a whole number of control periods.
    pub period_s: f64,
    /// The shape.
    #[serde(flatten)]
    pub shape: ShapeSpec,
}
