//! Switching joints to new segment lists while a run goes on.
//!
//! A switch gives a joint a new segment list in the form a config writes it (the first segment
//! at 0 s), and a time: a stated trajectory time or the joint's next period boundary (or the
//! start of its next segment, if that comes first). From the switch time `t_s` on, the joint
//! follows the new list shifted by `t_s`; its segments that would start at or after `t_s` are
//! dropped, the earlier ones stay, so the trajectory still describes the whole run (the summary's
//! period windows come from it). This is the same segment mechanism as the paper's 60 s switch:
//! the law sees the new period in [`super::Desired::period_s`] and resizes its memory then.
//!
//! [`Trajectory::prepare_switch`] builds the switched trajectory off the loop thread, every
//! buffer allocated; [`TrajectorySwitch::anchor`] fixes the switch times once the cycle that
//! applies it is known, without allocating or freeing (the dropped segments move to a reserved
//! list that goes back off the loop thread with the switch).

use super::{Segment, SegmentSpec, Trajectory, TrajectoryError};

/// When a joint switches to its new segments.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum SwitchTime {
    /// At this trajectory time [s]. If it has passed when the switch is applied (the change
    /// queued too long), the switch waits for the joint's next period boundary instead, as
    /// [`SwitchTime::NextPeriodBoundary`], so that the desired trajectory does not jump mid-period.
    At(f64),
    /// At the joint's next period boundary at or after the cycle that applies the switch (or at
    /// the start of its next segment, if that comes first).
    NextPeriodBoundary,
}

/// A trajectory with new segments for some joints, prepared off the loop thread.
#[derive(Debug, Clone)]
pub struct TrajectorySwitch {
    trajectory: Trajectory,
    joints: Vec<JointSwitch>,
}

#[derive(Debug, Clone)]
struct JointSwitch {
    joint: usize,
    /// Index of the first new segment in the joint's list (their starts are relative until
    /// anchored).
    first_new: usize,
    at: SwitchTime,
    /// The old segments dropped at anchoring (capacity reserved for all of them).
    retired: Vec<Segment>,
    /// The switch's trajectory cycle, once anchored.
    switch_k: Option<u64>,
    /// New minus old desired position at the switch [rad], once anchored.
    jump_rad: f64,
}

/// The next period boundary of a joint's segments `old` at or after trajectory cycle `min_k`
/// (or the start of its next segment, if that comes first).
fn next_boundary_k(old: &[Segment], min_k: u64, dt_s: f64) -> u64 {
    let i = old
        .iter()
        .rposition(|s| to_k(s.start_s, dt_s) <= min_k)
        .unwrap_or(0);
    let start_k = to_k(old[i].start_s, dt_s);
    let n = old[i].period_samples.max(1) as u64;
    let boundary = start_k + (min_k - start_k.min(min_k)).div_ceil(n) * n;
    old.get(i + 1)
        .map_or(boundary, |next| boundary.min(to_k(next.start_s, dt_s)))
}

/// The desired position of segments `segs` at trajectory cycle `k` (the one active then).
fn q_at(segs: &[Segment], k: u64, dt_s: f64) -> f64 {
    let seg = segs
        .iter()
        .rev()
        .find(|s| to_k(s.start_s, dt_s) <= k)
        .unwrap_or(&segs[0]);
    seg.shape.eval(k as f64 * dt_s - seg.start_s).0
}

fn to_k(t_s: f64, dt_s: f64) -> u64 {
    (t_s / dt_s).round().max(0.0) as u64
}

/// The start [s] of a new segment whose start relative to the switch is `relative_start_s`, for
/// a switch at trajectory cycle `switch_k`: counted in whole control periods, so a segment
/// starting at the switch starts exactly at that cycle's trajectory time `switch_k * dt`.
fn anchored_start_s(switch_k: u64, relative_start_s: f64, dt_s: f64) -> f64 {
    (switch_k + to_k(relative_start_s, dt_s)) as f64 * dt_s
}

/// The segment specs of a joint after a switch at trajectory cycle `switch_k`: the `old` ones
/// starting before it, then `new` (starting at 0) shifted to it. The same rule as
/// [`TrajectorySwitch::anchor`], for keeping a config in step with a switched trajectory.
pub fn switched_segments(
    old: &[SegmentSpec],
    new: &[SegmentSpec],
    switch_k: u64,
    dt_s: f64,
) -> Vec<SegmentSpec> {
    old.iter()
        .filter(|s| to_k(s.start_s, dt_s) < switch_k)
        .cloned()
        .chain(new.iter().map(|s| SegmentSpec {
            start_s: anchored_start_s(switch_k, s.start_s, dt_s),
            ..s.clone()
        }))
        .collect()
}

impl Trajectory {
    /// This trajectory with each `(joint, segments, time)` of `switches` to switch: `segments`
    /// are validated as a joint's list in a config (the first at 0 s). Allocates everything the
    /// switch needs; errors name the joint and segment.
    pub fn prepare_switch(
        &self,
        switches: &[(usize, Vec<SegmentSpec>, SwitchTime)],
    ) -> Result<TrajectorySwitch, TrajectoryError> {
        let mut trajectory = self.clone();
        let mut joints = Vec::with_capacity(switches.len());
        for (joint, specs, at) in switches {
            let joint = *joint;
            if joint >= self.dof() {
                return Err(TrajectoryError::EmptyJoint { joint });
            }
            if specs.is_empty() {
                return Err(TrajectoryError::EmptyJoint { joint });
            }
            let segs = &mut trajectory.joints[joint];
            let first_new = segs.len();
            segs.reserve_exact(specs.len());
            for (segment, spec) in specs.iter().enumerate() {
                segs.push(Self::compile(joint, segment, spec, specs, self.dt_s)?);
            }
            joints.push(JointSwitch {
                joint,
                first_new,
                at: *at,
                retired: Vec::with_capacity(first_new),
                switch_k: None,
                jump_rad: 0.0,
            });
        }
        Ok(TrajectorySwitch { trajectory, joints })
    }
}

impl TrajectorySwitch {
    /// Fixes every joint's switch time for a switch applied before trajectory cycle `k_now`
    /// (`tracking`: whether tracking has started; before it, a switch is never at time 0, the
    /// start the approach moves to). Allocation-free. Anchoring twice changes nothing.
    pub fn anchor(&mut self, k_now: u64, tracking: bool) {
        let dt_s = self.trajectory.dt_s;
        let min_k = if tracking { k_now } else { k_now.max(1) };
        for js in &mut self.joints {
            if js.switch_k.is_some() {
                continue;
            }
            let segs = &mut self.trajectory.joints[js.joint];
            let old = &segs[..js.first_new];
            let switch_k = match js.at {
                SwitchTime::At(t_s) if to_k(t_s, dt_s) >= k_now => to_k(t_s, dt_s).max(min_k),
                SwitchTime::At(_) | SwitchTime::NextPeriodBoundary => {
                    next_boundary_k(old, min_k, dt_s)
                }
            };
            // The new list's first segment starts at the switch, at phase 0.
            js.jump_rad = segs[js.first_new].shape.eval(0.0).0 - q_at(old, switch_k, dt_s);
            let keep = old
                .iter()
                .position(|s| to_k(s.start_s, dt_s) >= switch_k)
                .unwrap_or(js.first_new);
            js.retired.extend(segs.drain(keep..js.first_new));
            js.first_new = keep;
            for seg in &mut segs[keep..] {
                seg.start_s = anchored_start_s(switch_k, seg.start_s, dt_s);
            }
            js.switch_k = Some(switch_k);
        }
    }

    /// The switched joints and their switch cycles in trajectory time (`None` until anchored).
    pub fn switches(&self) -> impl Iterator<Item = (usize, Option<u64>)> + '_ {
        self.joints.iter().map(|js| (js.joint, js.switch_k))
    }

    /// The switched joints and their desired-position jumps at the switch, new minus old `q_d`
    /// [rad] (0 until anchored).
    pub fn jumps(&self) -> impl Iterator<Item = (usize, f64)> + '_ {
        self.joints.iter().map(|js| (js.joint, js.jump_rad))
    }

    /// The switched trajectory (anchored or not).
    pub fn trajectory(&self) -> &Trajectory {
        &self.trajectory
    }

    /// Swaps the switched trajectory with `current` (the one in use, which the switch then
    /// holds, to be dropped off the loop thread). Allocation-free.
    pub fn swap_with(&mut self, current: &mut Trajectory) {
        std::mem::swap(&mut self.trajectory, current);
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::trajectory::ShapeSpec;

    const DT: f64 = 1e-3;

    fn paper() -> Trajectory {
        Trajectory::new(&Trajectory::paper_segments(), DT).unwrap()
    }

    fn q3() -> Vec<SegmentSpec> {
        vec![SegmentSpec::new(0.0, 4.0, ShapeSpec::PaperQ3)]
    }

    #[test]
    fn a_switch_at_the_next_period_boundary_waits_for_the_joints_period_to_end() {
        let mut sw = paper()
            .prepare_switch(&[(1, q3(), SwitchTime::NextPeriodBoundary)])
            .unwrap();
        // Joint 2 (period 3 s) at 10.5 s: its next boundary is 12 s.
        sw.anchor(10_500, true);
        assert_eq!(sw.switches().collect::<Vec<_>>(), [(1, Some(12_000))]);
        let t = sw.trajectory();
        let expected = Trajectory::new(
            &[
                Trajectory::paper_segments()[0].clone(),
                switched_segments(&Trajectory::paper_segments()[1], &q3(), 12_000, DT),
            ],
            DT,
        )
        .unwrap();
        assert_eq!(*t, expected, "the paper's 60 s segment is dropped");
        assert_eq!(t.sample(11.999).period_s, [4.0, 3.0]);
        let at = t.sample(12_000.0 * DT);
        assert_eq!((at.period_s[1], at.q[1]), (4.0, 0.0));
        // Exactly on a boundary: switch there.
        let mut sw = paper()
            .prepare_switch(&[(1, q3(), SwitchTime::NextPeriodBoundary)])
            .unwrap();
        sw.anchor(9_000, true);
        assert_eq!(sw.switches().next(), Some((1, Some(9_000))));
    }

    #[test]
    fn the_next_segment_start_ends_the_wait_if_it_comes_first() {
        let mut sw = paper()
            .prepare_switch(&[(1, q3(), SwitchTime::NextPeriodBoundary)])
            .unwrap();
        // 58.5 s: the next 3 s boundary would be 60 s, where the paper's own switch is anyway.
        sw.anchor(58_500, true);
        assert_eq!(sw.switches().next(), Some((1, Some(60_000))));
        let segs = &sw.trajectory().joints[1];
        assert_eq!(segs.len(), 2);
        assert_eq!(
            sw.joints[0].retired.len(),
            1,
            "the paper's q3 at 60 s is replaced"
        );
    }

    #[test]
    fn a_stated_time_is_kept_unless_it_has_passed_then_the_next_boundary_is_taken() {
        let mut sw = paper()
            .prepare_switch(&[(0, q3(), SwitchTime::At(30.0))])
            .unwrap();
        sw.anchor(20_000, true);
        assert_eq!(sw.switches().next(), Some((0, Some(30_000))));
        let mut late = paper()
            .prepare_switch(&[(0, q3(), SwitchTime::At(30.0))])
            .unwrap();
        late.anchor(31_234, true);
        // Queued past its time: at joint 1's next 4 s boundary, not mid-period.
        assert_eq!(late.switches().next(), Some((0, Some(32_000))));
        let mut before_tracking = paper()
            .prepare_switch(&[(0, q3(), SwitchTime::At(0.0))])
            .unwrap();
        before_tracking.anchor(0, false);
        assert_eq!(before_tracking.switches().next(), Some((0, Some(1))));
    }

    #[test]
    fn the_jump_is_new_minus_old_desired_position_at_the_switch() {
        // The paper's own switch at 60 s (q2 -> q3 at phase 0) does not jump.
        let mut sw = paper()
            .prepare_switch(&[(1, q3(), SwitchTime::NextPeriodBoundary)])
            .unwrap();
        sw.anchor(58_500, true);
        assert_eq!(sw.jumps().next(), Some((1, 0.0)));
        // q3 on joint 1 at 1 s (mid-period of its q1): the jump is -q1(1 s).
        let mut mid = paper()
            .prepare_switch(&[(0, q3(), SwitchTime::At(1.0))])
            .unwrap();
        mid.anchor(500, true);
        let old_q = paper().sample(1.0).q[0];
        let new_q = mid.trajectory().sample(1.0).q[0];
        assert!(old_q.abs() > 0.1, "the test switches mid-period");
        assert_eq!(mid.jumps().next(), Some((0, new_q - old_q)));
    }

    #[test]
    fn anchoring_neither_allocates_nor_moves_the_segment_buffers() {
        let mut sw = paper()
            .prepare_switch(&[(1, q3(), SwitchTime::NextPeriodBoundary)])
            .unwrap();
        let (segs, retired) = (
            sw.trajectory.joints[1].as_ptr(),
            sw.joints[0].retired.as_ptr(),
        );
        sw.anchor(10_000, true);
        assert_eq!(sw.trajectory.joints[1].as_ptr(), segs);
        assert_eq!(sw.joints[0].retired.as_ptr(), retired);
    }

    #[test]
    fn new_segments_are_validated_as_a_config_list() {
        let bad = vec![SegmentSpec::new(1.0, 4.0, ShapeSpec::PaperQ3)];
        assert!(matches!(
            paper().prepare_switch(&[(1, bad, SwitchTime::NextPeriodBoundary)]),
            Err(TrajectoryError::FirstNotAtZero { joint: 1, .. })
        ));
        let bad = vec![SegmentSpec::new(0.0, 6.0, ShapeSpec::PaperQ3)];
        assert!(matches!(
            paper().prepare_switch(&[(0, bad, SwitchTime::NextPeriodBoundary)]),
            Err(TrajectoryError::PeriodNotMultipleOfShape { joint: 0, .. })
        ));
    }
}
