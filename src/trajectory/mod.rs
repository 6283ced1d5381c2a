//! Per-joint periodic desired trajectories: sequences of periodic segments with start times.
//!
//! Each segment has an analytic `q`, `qd`, `qdd` and a period. The paper's three shapes are
//! expressible, and users define their own periodic trajectories as Fourier series in config.
//!
//! [`SegmentSpec`]/[`ShapeSpec`] are what config files say; [`Trajectory`] is the validated, ready to
//! sample form. Sampling is a pure function of time and never allocates. The trajectory also gives the
//! per-joint period windows the run summary is computed over.

use std::f64::consts::PI;

use nalgebra::DVector;
use serde::{Deserialize, Serialize};
use thiserror::Error;

mod switch;
pub use switch::{switched_segments, SwitchTime, TrajectorySwitch};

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

impl ShapeSpec {
    /// The shape's own fundamental period [s], if it has one independent of `period_s`.
    pub fn natural_period_s(&self) -> Option<f64> {
        match self {
            ShapeSpec::PaperQ1 | ShapeSpec::PaperQ3 => Some(4.0),
            ShapeSpec::PaperQ2 => Some(3.0),
            ShapeSpec::Fourier { .. } => None,
        }
    }

    /// The name used in config (`shape = "..."`).
    pub fn name(&self) -> &'static str {
        match self {
            ShapeSpec::PaperQ1 => "paper-q1",
            ShapeSpec::PaperQ2 => "paper-q2",
            ShapeSpec::PaperQ3 => "paper-q3",
            ShapeSpec::Fourier { .. } => "fourier",
        }
    }
}

/// One periodic segment of a joint's trajectory, as written in config.
///
/// In TOML a segment is one flat table: `{ start_s = 0.0, period_s = 4.0, shape = "paper-q1" }` or
/// `{ start_s = 0.0, period_s = 2.0, shape = "fourier", sin = [0.5] }`. Unknown keys are rejected.
/// (Serde's `deny_unknown_fields` does not work through `#[serde(flatten)]`, so the flat table is
/// parsed as an internally tagged enum that carries `start_s` and `period_s` in every variant.)
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(from = "RawSegment", into = "RawSegment")]
pub struct SegmentSpec {
    /// When the segment starts [s]; it runs until the next segment's start (the last one forever).
    /// The first segment starts at 0; starts are increasing whole numbers of control periods.
    pub start_s: f64,
    /// The segment's period [s]; must be a whole number of control periods (and, for the paper
    /// shapes, a whole multiple of the shape's own period).
    pub period_s: f64,
    /// The shape.
    pub shape: ShapeSpec,
}

/// The serde form of [`SegmentSpec`]: one flat table, tagged by `shape`, with unknown keys rejected.
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(tag = "shape", rename_all = "kebab-case", deny_unknown_fields)]
enum RawSegment {
    PaperQ1 {
        start_s: f64,
        period_s: f64,
    },
    PaperQ2 {
        start_s: f64,
        period_s: f64,
    },
    PaperQ3 {
        start_s: f64,
        period_s: f64,
    },
    Fourier {
        start_s: f64,
        period_s: f64,
        #[serde(default)]
        offset: f64,
        #[serde(default)]
        cos: Vec<f64>,
        #[serde(default)]
        sin: Vec<f64>,
    },
}

impl From<RawSegment> for SegmentSpec {
    fn from(raw: RawSegment) -> Self {
        let (start_s, period_s, shape) = match raw {
            RawSegment::PaperQ1 { start_s, period_s } => (start_s, period_s, ShapeSpec::PaperQ1),
            RawSegment::PaperQ2 { start_s, period_s } => (start_s, period_s, ShapeSpec::PaperQ2),
            RawSegment::PaperQ3 { start_s, period_s } => (start_s, period_s, ShapeSpec::PaperQ3),
            RawSegment::Fourier {
                start_s,
                period_s,
                offset,
                cos,
                sin,
            } => (start_s, period_s, ShapeSpec::Fourier { offset, cos, sin }),
        };
        Self {
            start_s,
            period_s,
            shape,
        }
    }
}

impl From<SegmentSpec> for RawSegment {
    fn from(seg: SegmentSpec) -> Self {
        let SegmentSpec {
            start_s,
            period_s,
            shape,
        } = seg;
        match shape {
            ShapeSpec::PaperQ1 => RawSegment::PaperQ1 { start_s, period_s },
            ShapeSpec::PaperQ2 => RawSegment::PaperQ2 { start_s, period_s },
            ShapeSpec::PaperQ3 => RawSegment::PaperQ3 { start_s, period_s },
            ShapeSpec::Fourier { offset, cos, sin } => RawSegment::Fourier {
                start_s,
                period_s,
                offset,
                cos,
                sin,
            },
        }
    }
}

impl SegmentSpec {
    /// A segment starting at `start_s` [s] with period `period_s` [s].
    pub fn new(start_s: f64, period_s: f64, shape: ShapeSpec) -> Self {
        Self {
            start_s,
            period_s,
            shape,
        }
    }
}

/// Why a set of segments is not a valid trajectory. Joint and segment indices are 0-based.
#[derive(Debug, Clone, PartialEq, Error)]
pub enum TrajectoryError {
    /// The control period is not positive and finite.
    #[error("control period dt = {dt_s} s must be positive and finite")]
    InvalidDt {
        /// The offending control period [s].
        dt_s: f64,
    },
    /// No joint has a segment list.
    #[error("the trajectory has no joints")]
    NoJoints,
    /// A joint has no segments.
    #[error("joint index {joint}: no trajectory segments")]
    EmptyJoint {
        /// Joint index.
        joint: usize,
    },
    /// The first segment of a joint does not start at 0 s.
    #[error("joint index {joint} segment index 0: start_s = {start_s} s, the first segment must start at 0")]
    FirstNotAtZero {
        /// Joint index.
        joint: usize,
        /// The first segment's start [s].
        start_s: f64,
    },
    /// A segment's start is not finite or not after the previous segment's start.
    #[error(
        "joint index {joint} segment index {segment}: start_s = {start_s} s must be finite and after the previous start {previous_s} s"
    )]
    StartNotIncreasing {
        /// Joint index.
        joint: usize,
        /// Segment index.
        segment: usize,
        /// This segment's start [s].
        start_s: f64,
        /// The previous segment's start [s].
        previous_s: f64,
    },
    /// A segment's start is not a whole number of control periods.
    #[error(
        "joint index {joint} segment index {segment}: start_s = {start_s} s is not a whole number of control periods (dt = {dt_s} s)"
    )]
    StartNotMultipleOfDt {
        /// Joint index.
        joint: usize,
        /// Segment index.
        segment: usize,
        /// The offending start [s].
        start_s: f64,
        /// The control period [s].
        dt_s: f64,
    },
    /// A segment's period is not positive and finite.
    #[error(
        "joint index {joint} segment index {segment}: period_s = {period_s} s must be positive and finite"
    )]
    InvalidPeriod {
        /// Joint index.
        joint: usize,
        /// Segment index.
        segment: usize,
        /// The offending period [s].
        period_s: f64,
    },
    /// A segment's period is not a whole number of control periods.
    #[error(
        "joint index {joint} segment index {segment}: period_s = {period_s} s is not a whole number of control periods (dt = {dt_s} s)"
    )]
    PeriodNotMultipleOfDt {
        /// Joint index.
        joint: usize,
        /// Segment index.
        segment: usize,
        /// The offending period [s].
        period_s: f64,
        /// The control period [s].
        dt_s: f64,
    },
    /// A paper shape was given a period that is not a whole multiple of its own period.
    #[error(
        "joint index {joint} segment index {segment}: shape {shape} repeats every {natural_s} s, period_s = {period_s} s is not a multiple of it"
    )]
    PeriodNotMultipleOfShape {
        /// Joint index.
        joint: usize,
        /// Segment index.
        segment: usize,
        /// The shape's config name.
        shape: &'static str,
        /// The shape's own period [s].
        natural_s: f64,
        /// The given period [s].
        period_s: f64,
    },
    /// A Fourier coefficient is NaN or infinite.
    #[error(
        "joint index {joint} segment index {segment}: Fourier coefficient `{which}` is not finite"
    )]
    NonFiniteCoefficient {
        /// Joint index.
        joint: usize,
        /// Segment index.
        segment: usize,
        /// Which coefficient (`offset`, `cos[i]` or `sin[i]`, 0-based).
        which: String,
    },
}

/// The desired motion of all joints at one instant. Sized once ([`Desired::zeros`]) and
/// refilled in place by [`Trajectory::sample_into`].
#[derive(Debug, Clone, PartialEq)]
pub struct Desired {
    /// Desired positions [rad].
    pub q: DVector<f64>,
    /// Desired velocities [rad/s].
    pub qd: DVector<f64>,
    /// Desired accelerations [rad/s^2].
    pub qdd: DVector<f64>,
    /// Each joint's current trajectory period [s].
    pub period_s: Vec<f64>,
}

impl Desired {
    /// All zeros for `dof` joints.
    pub fn zeros(dof: usize) -> Self {
        Self {
            q: DVector::zeros(dof),
            qd: DVector::zeros(dof),
            qdd: DVector::zeros(dof),
            period_s: vec![0.0; dof],
        }
    }

    /// Number of joints.
    pub fn dof(&self) -> usize {
        self.q.len()
    }
}

/// One period window `[start_s, end_s)` of a joint's trajectory [s].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PeriodWindow {
    /// Window start [s].
    pub start_s: f64,
    /// Window end (exclusive) [s].
    pub end_s: f64,
}

/// A validated shape, ready to evaluate.
#[derive(Debug, Clone, PartialEq)]
enum Shape {
    PaperQ1,
    PaperQ2,
    PaperQ3,
    Fourier {
        offset: f64,
        w: f64,
        cos: Vec<f64>,
        sin: Vec<f64>,
    },
}

impl Shape {
    /// `(q, qd, qdd)` at segment-local time `tau` [s].
    fn eval(&self, tau: f64) -> (f64, f64, f64) {
        match self {
            Shape::PaperQ1 => {
                let a = PI / 2.0;
                let (sa, ca) = (a * tau).sin_cos();
                let (s2a, c2a) = (2.0 * a * tau).sin_cos();
                let (su, cu) = sa.sin_cos();
                let (du, ddu) = (a * ca, -a * a * sa);
                (
                    su - 0.5 * s2a,
                    cu * du - a * c2a,
                    -su * du * du + cu * ddu + 2.0 * a * a * s2a,
                )
            }
            Shape::PaperQ2 => harmonic_pair(PI / 3.0, -PI / 6.0, 2.0 * PI / 3.0, tau),
            Shape::PaperQ3 => {
                let c = PI / 27f64.sqrt();
                harmonic_pair(2.0 * c, -c, PI / 2.0, tau)
            }
            Shape::Fourier {
                offset,
                w,
                cos,
                sin,
            } => {
                let (mut q, mut qd, mut qdd) = (*offset, 0.0, 0.0);
                let harmonics = cos.len().max(sin.len());
                for k in 0..harmonics {
                    let wk = w * (k + 1) as f64;
                    let (s, c) = (wk * tau).sin_cos();
                    let a = cos.get(k).copied().unwrap_or(0.0);
                    let b = sin.get(k).copied().unwrap_or(0.0);
                    q += a * c + b * s;
                    qd += wk * (-a * s + b * c);
                    qdd -= wk * wk * (a * c + b * s);
                }
                (q, qd, qdd)
            }
        }
    }
}

/// `b1 sin(w tau) + b2 sin(2 w tau)` and its derivatives.
fn harmonic_pair(b1: f64, b2: f64, w: f64, tau: f64) -> (f64, f64, f64) {
    let (s1, c1) = (w * tau).sin_cos();
    let (s2, c2) = (2.0 * w * tau).sin_cos();
    (
        b1 * s1 + b2 * s2,
        w * (b1 * c1 + 2.0 * b2 * c2),
        -w * w * (b1 * s1 + 4.0 * b2 * s2),
    )
}

#[derive(Debug, Clone, PartialEq)]
struct Segment {
    start_s: f64,
    period_s: f64,
    period_samples: usize,
    shape: Shape,
}

/// A validated per-joint periodic trajectory for `N` joints at control period `dt`.
#[derive(Debug, Clone, PartialEq)]
pub struct Trajectory {
    joints: Vec<Vec<Segment>>,
    dt_s: f64,
}

/// Relative tolerance for "a whole number of" checks.
const WHOLE_TOL: f64 = 1e-9;

fn whole_count(x: f64) -> Option<usize> {
    let r = x.round();
    ((x - r).abs() <= WHOLE_TOL * x.abs().max(1.0) && r >= 1.0).then_some(r as usize)
}

impl Trajectory {
    /// Validate per-joint segment lists for control period `dt_s` [s].
    pub fn new(segments: &[Vec<SegmentSpec>], dt_s: f64) -> Result<Self, TrajectoryError> {
        if !(dt_s.is_finite() && dt_s > 0.0) {
            return Err(TrajectoryError::InvalidDt { dt_s });
        }
        if segments.is_empty() {
            return Err(TrajectoryError::NoJoints);
        }
        let mut joints: Vec<Vec<Segment>> = vec![Vec::new(); segments.len()];
        for (joint, specs) in segments.iter().enumerate() {
            if specs.is_empty() {
                return Err(TrajectoryError::EmptyJoint { joint });
            }
            for (segment, spec) in specs.iter().enumerate() {
                joints[joint].push(Self::compile(joint, segment, spec, specs, dt_s)?);
            }
        }
        Ok(Self { joints, dt_s })
    }

    fn compile(
        joint: usize,
        segment: usize,
        spec: &SegmentSpec,
        specs: &[SegmentSpec],
        dt_s: f64,
    ) -> Result<Segment, TrajectoryError> {
        if segment == 0 {
            if spec.start_s != 0.0 {
                return Err(TrajectoryError::FirstNotAtZero {
                    joint,
                    start_s: spec.start_s,
                });
            }
        } else {
            let previous_s = specs[segment - 1].start_s;
            if !(spec.start_s.is_finite() && spec.start_s > previous_s) {
                return Err(TrajectoryError::StartNotIncreasing {
                    joint,
                    segment,
                    start_s: spec.start_s,
                    previous_s,
                });
            }
            if whole_count(spec.start_s / dt_s).is_none() {
                return Err(TrajectoryError::StartNotMultipleOfDt {
                    joint,
                    segment,
                    start_s: spec.start_s,
                    dt_s,
                });
            }
        }
        let period_s = spec.period_s;
        if !(period_s.is_finite() && period_s > 0.0) {
            return Err(TrajectoryError::InvalidPeriod {
                joint,
                segment,
                period_s,
            });
        }
        let period_samples =
            whole_count(period_s / dt_s).ok_or(TrajectoryError::PeriodNotMultipleOfDt {
                joint,
                segment,
                period_s,
                dt_s,
            })?;
        if let Some(natural_s) = spec.shape.natural_period_s() {
            if whole_count(period_s / natural_s).is_none() {
                return Err(TrajectoryError::PeriodNotMultipleOfShape {
                    joint,
                    segment,
                    shape: spec.shape.name(),
                    natural_s,
                    period_s,
                });
            }
        }
        let shape = match &spec.shape {
            ShapeSpec::PaperQ1 => Shape::PaperQ1,
            ShapeSpec::PaperQ2 => Shape::PaperQ2,
            ShapeSpec::PaperQ3 => Shape::PaperQ3,
            ShapeSpec::Fourier { offset, cos, sin } => {
                let bad = |which: String| TrajectoryError::NonFiniteCoefficient {
                    joint,
                    segment,
                    which,
                };
                if !offset.is_finite() {
                    return Err(bad("offset".into()));
                }
                if let Some(i) = cos.iter().position(|c| !c.is_finite()) {
                    return Err(bad(format!("cos[{i}]")));
                }
                if let Some(i) = sin.iter().position(|c| !c.is_finite()) {
                    return Err(bad(format!("sin[{i}]")));
                }
                Shape::Fourier {
                    offset: *offset,
                    w: 2.0 * PI / period_s,
                    cos: cos.clone(),
                    sin: sin.clone(),
                }
            }
        };
        Ok(Segment {
            start_s: spec.start_s,
            period_s,
            period_samples,
            shape,
        })
    }

    /// The paper's trajectory: joint 1 `q_d1` (T = 4 s) throughout; joint 2 `q_d2` (T = 3 s) from 0 s
    /// and `q_d3` (T = 4 s) from 60 s.
    pub fn paper_segments() -> Vec<Vec<SegmentSpec>> {
        vec![
            vec![SegmentSpec::new(0.0, 4.0, ShapeSpec::PaperQ1)],
            vec![
                SegmentSpec::new(0.0, 3.0, ShapeSpec::PaperQ2),
                SegmentSpec::new(60.0, 4.0, ShapeSpec::PaperQ3),
            ],
        ]
    }

    /// The control period the trajectory was validated for [s].
    pub fn dt_s(&self) -> f64 {
        self.dt_s
    }

    /// The segment of `joint` active at time `t` [s]: the last one whose start is at or before `t`
    /// (with a tolerance of 1e-6 dt, so that `t = k dt` lands on the segment starting at that sample).
    fn active(&self, joint: usize, t: f64) -> &Segment {
        let segs = &self.joints[joint];
        let tol = 1e-6 * self.dt_s;
        segs.iter()
            .rev()
            .find(|s| t + tol >= s.start_s)
            .unwrap_or(&segs[0])
    }

    /// Number of joints.
    pub fn dof(&self) -> usize {
        self.joints.len()
    }

    /// Desired positions, velocities, accelerations and current periods at time `t` [s], written
    /// into `d` (sized for this trajectory's joints).
    ///
    /// Evaluated analytically in segment-local time; does not allocate.
    pub fn sample_into(&self, t: f64, d: &mut Desired) {
        for j in 0..self.dof() {
            let seg = self.active(j, t);
            let (q, qd, qdd) = seg.shape.eval(t - seg.start_s);
            d.q[j] = q;
            d.qd[j] = qd;
            d.qdd[j] = qdd;
            d.period_s[j] = seg.period_s;
        }
    }

    /// [`Self::sample_into`] a new [`Desired`] (allocates; for set-up and tests).
    pub fn sample(&self, t: f64) -> Desired {
        let mut d = Desired::zeros(self.dof());
        self.sample_into(t, &mut d);
        d
    }

    /// The most samples any period of `joint` spans (`max round(T / dt)`), for sizing learning memory.
    ///
    /// # Panics
    /// If `joint >= dof`.
    pub fn max_period_samples(&self, joint: usize) -> usize {
        self.joints[joint]
            .iter()
            .map(|s| s.period_samples)
            .max()
            .unwrap_or(0)
    }

    /// [`Self::max_period_samples`] for every joint.
    pub fn memory_capacity(&self) -> Vec<usize> {
        (0..self.dof())
            .map(|j| self.max_period_samples(j))
            .collect()
    }

    /// The `[start, end)` windows of `joint`'s own periods over `[0, duration_s)` [s].
    ///
    /// Each segment contributes whole periods from its start; a window is cut short only where the next
    /// segment starts or the run ends inside it. Window bounds are rounded to whole control periods.
    ///
    /// # Panics
    /// If `joint >= dof`.
    pub fn period_windows(&self, joint: usize, duration_s: f64) -> Vec<PeriodWindow> {
        let mut out = Vec::new();
        self.period_windows_into(joint, duration_s, &mut out);
        out
    }

    /// [`Self::period_windows`] into `out` (cleared first); allocation-free while `out` has the
    /// capacity.
    ///
    /// # Panics
    /// If `joint >= dof`.
    pub fn period_windows_into(&self, joint: usize, duration_s: f64, out: &mut Vec<PeriodWindow>) {
        out.clear();
        let mut next = self.first_window_from(joint, 0, duration_s);
        while let Some((at, window)) = next {
            out.push(window);
            next = self.next_window(joint, at, duration_s);
        }
    }

    /// Window `at.period` of segment `at.segment` of `joint` over `[0, duration_s)` [s], if the run
    /// has it: the one rule behind [`Self::period_windows`], evaluated for one window in time
    /// independent of the run's length (for a summary that follows the run window by window).
    ///
    /// # Panics
    /// If `joint >= dof`.
    pub fn period_window(
        &self,
        joint: usize,
        at: WindowIndex,
        duration_s: f64,
    ) -> Option<PeriodWindow> {
        // Decisions are taken on cycle indices (robust to rounding); the reported bounds are
        // `start + j T` so that whole-second windows print as whole seconds.
        let dt = self.dt_s;
        let to_k = |t: f64| (t / dt).round().max(0.0) as u64;
        let run_end_k = to_k(duration_s);
        let segs = &self.joints[joint];
        let seg = segs.get(at.segment)?;
        let (seg_end_s, seg_end_k) = match segs.get(at.segment + 1) {
            Some(next) if to_k(next.start_s) < run_end_k => (next.start_s, to_k(next.start_s)),
            _ => (duration_s, run_end_k),
        };
        let start_s = seg.start_s + at.period as f64 * seg.period_s;
        if to_k(start_s) >= seg_end_k {
            return None;
        }
        let full_end_s = start_s + seg.period_s;
        let end_s = if to_k(full_end_s) >= seg_end_k {
            seg_end_s
        } else {
            full_end_s
        };
        Some(PeriodWindow { start_s, end_s })
    }

    /// The first window of `joint` in segment `segment` or a later one (work bounded by the
    /// number of segments, not the run's length).
    pub fn first_window_from(
        &self,
        joint: usize,
        segment: usize,
        duration_s: f64,
    ) -> Option<(WindowIndex, PeriodWindow)> {
        (segment..self.joints[joint].len()).find_map(|segment| {
            let at = WindowIndex { segment, period: 0 };
            self.period_window(joint, at, duration_s).map(|w| (at, w))
        })
    }

    /// The window of `joint` after the one at `at`: the segment's next period, or the first
    /// window of a later segment.
    pub fn next_window(
        &self,
        joint: usize,
        at: WindowIndex,
        duration_s: f64,
    ) -> Option<(WindowIndex, PeriodWindow)> {
        let next = WindowIndex {
            period: at.period + 1,
            ..at
        };
        self.period_window(joint, next, duration_s)
            .map(|w| (next, w))
            .or_else(|| self.first_window_from(joint, at.segment + 1, duration_s))
    }
}

/// Where a period window lies in a joint's segment list: its segment and the period in it.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct WindowIndex {
    /// Segment index in the joint's list.
    pub segment: usize,
    /// Period index from the segment's start.
    pub period: u64,
}

#[cfg(test)]
mod tests {
    use super::*;

    fn paper() -> Trajectory {
        Trajectory::new(&Trajectory::paper_segments(), 1e-3).unwrap()
    }

    fn fourier(period_s: f64, offset: f64, cos: Vec<f64>, sin: Vec<f64>) -> SegmentSpec {
        SegmentSpec::new(0.0, period_s, ShapeSpec::Fourier { offset, cos, sin })
    }

    fn check_derivatives(traj: &Trajectory, t0: f64, t1: f64) {
        let h = 1e-5;
        let mut t = t0;
        while t < t1 {
            let (m, c, p) = (traj.sample(t - h), traj.sample(t), traj.sample(t + h));
            let qd_fd = (p.q[0] - m.q[0]) / (2.0 * h);
            let qdd_fd = (p.qd[0] - m.qd[0]) / (2.0 * h);
            assert!(
                (qd_fd - c.qd[0]).abs() < 1e-7,
                "qd at {t}: {qd_fd} vs {}",
                c.qd[0]
            );
            assert!(
                (qdd_fd - c.qdd[0]).abs() < 1e-6,
                "qdd at {t}: {qdd_fd} vs {}",
                c.qdd[0]
            );
            t += 0.0137;
        }
    }

    #[test]
    fn analytic_derivatives_match_finite_differences_for_every_shape() {
        let shapes = [
            SegmentSpec::new(0.0, 4.0, ShapeSpec::PaperQ1),
            SegmentSpec::new(0.0, 3.0, ShapeSpec::PaperQ2),
            SegmentSpec::new(0.0, 4.0, ShapeSpec::PaperQ3),
            fourier(2.0, 0.1, vec![0.3, -0.2, 0.05], vec![0.4]),
        ];
        for spec in shapes {
            let traj = Trajectory::new(&[vec![spec]], 1e-3).unwrap();
            check_derivatives(&traj, 0.01, 8.0);
        }
    }

    #[test]
    fn paper_q2_and_q3_equal_their_fourier_forms() {
        let c = PI / 27f64.sqrt();
        let q2 = Trajectory::new(
            &[
                vec![SegmentSpec::new(0.0, 3.0, ShapeSpec::PaperQ2)],
                vec![fourier(3.0, 0.0, vec![], vec![PI / 3.0, -PI / 6.0])],
            ],
            1e-3,
        )
        .unwrap();
        let q3 = Trajectory::new(
            &[
                vec![SegmentSpec::new(0.0, 4.0, ShapeSpec::PaperQ3)],
                vec![fourier(4.0, 0.0, vec![0.0, 0.0], vec![2.0 * c, -c])],
            ],
            1e-3,
        )
        .unwrap();
        for traj in [q2, q3] {
            for k in 0..10_000 {
                let d = traj.sample(k as f64 * 1e-3);
                assert!((d.q[0] - d.q[1]).abs() < 1e-12);
                assert!((d.qd[0] - d.qd[1]).abs() < 1e-12);
                assert!((d.qdd[0] - d.qdd[1]).abs() < 1e-11);
            }
        }
    }

    #[test]
    fn paper_shapes_match_the_printed_formulas() {
        let traj = paper();
        for k in 0..1000 {
            let t = k as f64 * 0.0537;
            let d = traj.sample(t);
            let q1 = (PI * t / 2.0).sin().sin() - 0.5 * (PI * t).sin();
            assert!((d.q[0] - q1).abs() < 1e-12);
            let q2 = if t < 60.0 {
                PI / 3.0 * ((2.0 * PI * t / 3.0).sin() - 0.5 * (4.0 * PI * t / 3.0).sin())
            } else {
                let tau = t - 60.0;
                PI / 27f64.sqrt() * (2.0 * (PI * tau / 2.0).sin() - (PI * tau).sin())
            };
            assert!((d.q[1] - q2).abs() < 1e-9, "t = {t}");
        }
    }

    #[test]
    fn the_segment_switch_happens_at_its_start_sample() {
        let traj = paper();
        let before = traj.sample(59_999.0 * 1e-3);
        let at = traj.sample(60_000.0 * 1e-3);
        assert_eq!(before.period_s, [4.0, 3.0]);
        assert_eq!(at.period_s, [4.0, 4.0]);
        assert_eq!(at.q[1], 0.0);
    }

    #[test]
    fn joint_two_of_the_paper_has_twenty_three_second_then_fifteen_four_second_windows() {
        let traj = paper();
        let w = traj.period_windows(1, 120.0);
        assert_eq!(w.len(), 35);
        for (i, win) in w.iter().enumerate() {
            let len = win.end_s - win.start_s;
            let expected = if i < 20 { 3.0 } else { 4.0 };
            assert!((len - expected).abs() < 1e-9, "window {i}: {win:?}");
        }
        assert_eq!(
            (w[19].end_s, w[20].start_s, w[34].end_s),
            (60.0, 60.0, 120.0)
        );
        assert_eq!(traj.period_windows(0, 120.0).len(), 30);
    }

    #[test]
    fn a_trailing_partial_window_appears_only_when_the_duration_cuts_a_period() {
        let traj = paper();
        let w = traj.period_windows(0, 10.0);
        assert_eq!(w.len(), 3);
        assert_eq!((w[2].start_s, w[2].end_s), (8.0, 10.0));
        assert_eq!(traj.period_windows(0, 8.0).len(), 2);
        // A segment that starts inside a period cuts the previous window there.
        let cut = Trajectory::new(
            &[vec![
                SegmentSpec::new(0.0, 3.0, ShapeSpec::PaperQ2),
                SegmentSpec::new(4.5, 4.0, ShapeSpec::PaperQ1),
            ]],
            1e-3,
        )
        .unwrap();
        let w = cut.period_windows(0, 10.0);
        let bounds: Vec<(f64, f64)> = w.iter().map(|w| (w.start_s, w.end_s)).collect();
        assert_eq!(bounds, [(0.0, 3.0), (3.0, 4.5), (4.5, 8.5), (8.5, 10.0)]);
    }

    #[test]
    fn max_period_samples_is_the_longest_period_in_samples() {
        let traj = paper();
        assert_eq!(traj.max_period_samples(0), 4000);
        assert_eq!(traj.max_period_samples(1), 4000);
        let short = Trajectory::new(&[vec![fourier(0.5, 0.0, vec![1.0], vec![])]], 1e-3);
        assert_eq!(short.unwrap().memory_capacity(), [500]);
    }

    #[test]
    fn invalid_segments_are_rejected_naming_joint_and_segment() {
        let ok = SegmentSpec::new(0.0, 4.0, ShapeSpec::PaperQ1);
        let at = |s: f64, p: f64| SegmentSpec::new(s, p, ShapeSpec::PaperQ1);
        let check = |joint2: Vec<SegmentSpec>, dt: f64| {
            Trajectory::new(&[vec![ok.clone()], joint2], dt).unwrap_err()
        };
        assert_eq!(
            check(vec![], 1e-3),
            TrajectoryError::EmptyJoint { joint: 1 }
        );
        assert!(matches!(
            check(vec![at(1.0, 4.0)], 1e-3),
            TrajectoryError::FirstNotAtZero { joint: 1, .. }
        ));
        assert!(matches!(
            check(vec![at(0.0, 4.0), at(8.0, 4.0), at(8.0, 4.0)], 1e-3),
            TrajectoryError::StartNotIncreasing {
                joint: 1,
                segment: 2,
                ..
            }
        ));
        assert!(matches!(
            check(vec![at(0.0, 4.0), at(f64::NAN, 4.0)], 1e-3),
            TrajectoryError::StartNotIncreasing {
                joint: 1,
                segment: 1,
                ..
            }
        ));
        assert!(matches!(
            check(vec![at(0.0, 4.0), at(8.0005, 4.0)], 1e-3),
            TrajectoryError::StartNotMultipleOfDt {
                joint: 1,
                segment: 1,
                ..
            }
        ));
        for bad in [0.0, -4.0, f64::INFINITY, f64::NAN] {
            assert!(matches!(
                check(vec![at(0.0, 4.0), at(4.0, bad)], 1e-3),
                TrajectoryError::InvalidPeriod {
                    joint: 1,
                    segment: 1,
                    ..
                }
            ));
        }
        let f = |p: f64| fourier(p, 0.0, vec![], vec![1.0]);
        assert!(matches!(
            check(vec![f(2.0005)], 1e-3),
            TrajectoryError::PeriodNotMultipleOfDt {
                joint: 1,
                segment: 0,
                ..
            }
        ));
        assert!(Trajectory::new(&[vec![ok.clone()], vec![f(0.3)]], 1e-3).is_ok());
        assert!(matches!(
            check(vec![at(0.0, 6.0)], 1e-3),
            TrajectoryError::PeriodNotMultipleOfShape {
                joint: 1,
                segment: 0,
                ..
            }
        ));
        assert!(matches!(
            check(vec![fourier(1.0, 0.0, vec![0.0, f64::NAN], vec![])], 1e-3),
            TrajectoryError::NonFiniteCoefficient { joint: 1, segment: 0, ref which } if which == "cos[1]"
        ));
        assert!(matches!(
            check(vec![at(0.0, 4.0)], 0.0),
            TrajectoryError::InvalidDt { .. }
        ));
    }

    #[test]
    fn segments_parse_from_flat_toml_tables() {
        #[derive(Deserialize)]
        struct Doc {
            segments: Vec<SegmentSpec>,
        }
        let doc: Doc = toml::from_str(
            r#"segments = [
                { start_s = 0.0, period_s = 3.0, shape = "paper-q2" },
                { start_s = 60.0, period_s = 2.0, shape = "fourier", offset = 0.1, sin = [0.5, 0.25] },
            ]"#,
        )
        .unwrap();
        assert_eq!(
            doc.segments[0],
            SegmentSpec::new(0.0, 3.0, ShapeSpec::PaperQ2)
        );
        assert_eq!(
            doc.segments[1],
            SegmentSpec::new(
                60.0,
                2.0,
                ShapeSpec::Fourier {
                    offset: 0.1,
                    cos: vec![],
                    sin: vec![0.5, 0.25]
                }
            )
        );
        let back = toml::to_string(&Doc2 {
            segments: doc.segments.clone(),
        })
        .unwrap();
        let again: Doc = toml::from_str(&back).unwrap();
        assert_eq!(again.segments, doc.segments);

        #[derive(Serialize)]
        struct Doc2 {
            segments: Vec<SegmentSpec>,
        }
    }

    #[test]
    fn an_unknown_key_in_a_segment_is_rejected_by_toml() {
        #[derive(Debug, Deserialize)]
        #[allow(dead_code)]
        struct Doc {
            segment: SegmentSpec,
        }
        for text in [
            r#"segment = { start_s = 0.0, period_s = 4.0, shape = "paper-q1", amplitude = 2.0 }"#,
            r#"segment = { start_s = 0.0, period_s = 4.0, shape = "fourier", sine = [1.0] }"#,
            r#"segment = { start_s = 0.0, period_s = 4.0, shape = "paper-q1", sin = [1.0] }"#,
        ] {
            let err = toml::from_str::<Doc>(text).unwrap_err().to_string();
            assert!(err.contains("unknown field"), "{err}");
        }
        let err = toml::from_str::<Doc>(r#"segment = { start_s = 0.0, shape = "paper-q1" }"#)
            .unwrap_err()
            .to_string();
        assert!(err.contains("period_s"), "{err}");
        let err = toml::from_str::<Doc>(
            r#"segment = { start_s = 0.0, period_s = 1.0, shape = "circle" }"#,
        )
        .unwrap_err()
        .to_string();
        assert!(err.contains("circle"), "{err}");
    }
}
