//! halc's own simulated arm behind the drives: the plant of plant-sim (`halc::drive::SimArm`),
//! the config's true parameters integrated with RK4 under zero-order-hold torque.
//!
//! A step of `dt` gets `ceil(dt / 1 ms × substeps)` RK4 sub-steps (at least 1), so a 1 ms step
//! is exactly SimArm's `Rk4::step(model, state, tau, dt, substeps)`: for the same torques in
//! 1 ms steps the states are bit-identical. Brake: while any drive is not in Operation enabled
//! (or a joint has no drive), the whole arm holds its position with zero velocity, as SimArm does
//! while disabled. A simplification: a real arm brakes per joint.

use crate::joint::ArmModel;
use halc::config::Config;
use halc::experiment::ExperimentError;
use halc::model::{ArmDynamics, ArmState, PlantModel, Rk4};
use std::num::NonZeroU32;

/// One millisecond [ns]: the step `config.plant.substeps` refers to.
const MS_NS: u64 = 1_000_000;

/// halc's plant model could not be built from the config.
#[derive(Debug, thiserror::Error)]
#[error("cannot build halc's plant model: {0}")]
pub struct HalcArmError(#[from] pub ExperimentError);

/// halc's simulated arm (see the module docs).
#[derive(Debug, Clone)]
pub struct HalcArm {
    model: PlantModel,
    state: ArmState,
    rk4: Rk4,
    substeps_per_ms: NonZeroU32,
    released: bool,
}

impl HalcArm {
    /// The arm of `[plant]`: true parameters, initial state `q0_rad` / `qd0_rad_s`, `substeps`
    /// RK4 steps per millisecond; braked until every drive is in Operation enabled.
    pub fn from_config(config: &Config) -> Result<Self, HalcArmError> {
        let plant = &config.plant;
        let model = halc::experiment::plant_model(config)?;
        Ok(Self {
            rk4: Rk4::new(model.dof()),
            model,
            state: ArmState::from_slices(&plant.q0_rad, &plant.qd0_rad_s),
            substeps_per_ms: NonZeroU32::new(plant.substeps).unwrap_or(NonZeroU32::MIN),
            released: false,
        })
    }

    /// The current state.
    pub fn state(&self) -> &ArmState {
        &self.state
    }

    /// True while the brake holds the arm.
    pub fn is_braked(&self) -> bool {
        !self.released
    }

    /// RK4 sub-steps for a step of `dt_s` [s]: `ceil(dt / 1 ms × substeps)`, at least 1.
    pub fn substeps_for(&self, dt_s: f64) -> NonZeroU32 {
        let dt_ns = (dt_s * 1e9).round().max(0.0) as u64;
        let n = (dt_ns.saturating_mul(u64::from(self.substeps_per_ms.get()))).div_ceil(MS_NS);
        NonZeroU32::new(u32::try_from(n).unwrap_or(u32::MAX)).unwrap_or(NonZeroU32::MIN)
    }
}

impl ArmModel for HalcArm {
    fn dof(&self) -> usize {
        self.model.dof()
    }

    fn set_drives_enabled(&mut self, enabled: &[bool]) {
        self.released = enabled.len() == self.dof() && enabled.iter().all(|&e| e);
    }

    fn step(&mut self, tau_nm: &[f64], dt_s: f64) {
        if !self.released {
            self.state.qd.fill(0.0);
            return;
        }
        let substeps = self.substeps_for(dt_s);
        self.rk4
            .step(&self.model, &mut self.state, tau_nm, dt_s, substeps);
    }

    fn position_rad(&self, joint: usize) -> f64 {
        self.state.q.get(joint).copied().unwrap_or(0.0)
    }

    fn velocity_rad_s(&self, joint: usize) -> f64 {
        self.state.qd.get(joint).copied().unwrap_or(0.0)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::ring::step_s;
    use halc::drive::{CycleTime, Drive, SimArm};

    /// A torque sequence that moves the arm both ways.
    fn torque(k: usize, dof: usize) -> Vec<f64> {
        (0..dof)
            .map(|j| 8.0 * ((k as f64) * 0.013 + j as f64).sin())
            .collect()
    }

    fn assert_same_bits(a: &ArmState, b: &ArmState, k: usize) {
        for j in 0..a.q.len() {
            assert_eq!(a.q[j].to_bits(), b.q[j].to_bits(), "q[{j}] at step {k}");
            assert_eq!(a.qd[j].to_bits(), b.qd[j].to_bits(), "qd[{j}] at step {k}");
        }
    }

    fn compare_with_sim_arm(config: &Config, steps: usize) {
        let mut sim = SimArm::from_config(config).unwrap();
        sim.enable().unwrap();
        let mut arm = HalcArm::from_config(config).unwrap();
        let dof = arm.dof();
        arm.set_drives_enabled(&vec![true; dof]);
        let time = CycleTime {
            now_ns: 0,
            period_ns: 1_000_000,
        };
        for k in 0..steps {
            assert_same_bits(arm.state(), sim.state(), k);
            let tau = torque(k, dof);
            sim.write(&time, &tau).unwrap();
            // The dt the ring passes for a 1 ms sub-step.
            arm.step(&tau, step_s(1_000_000));
        }
        assert_same_bits(arm.state(), sim.state(), steps);
        assert!(arm.state().q.iter().all(|q| q.is_finite()));
        assert!(arm.state().q.amax() > 0.05, "the arm moved");
    }

    #[test]
    fn in_1_ms_steps_it_is_bit_identical_to_halc_sim_arm() {
        compare_with_sim_arm(&Config::paper_default(), 3000);
    }

    #[test]
    fn with_several_substeps_it_is_still_bit_identical() {
        let mut config = Config::paper_default();
        config.plant.substeps = 4;
        config.plant.q0_rad = vec![0.3, -0.2];
        let arm = HalcArm::from_config(&config).unwrap();
        assert_eq!(arm.substeps_for(step_s(1_000_000)).get(), 4);
        assert_eq!(arm.substeps_for(step_s(250_000)).get(), 1);
        assert_eq!(arm.substeps_for(step_s(250_001)).get(), 2);
        assert_eq!(arm.substeps_for(step_s(1)).get(), 1);
        compare_with_sim_arm(&config, 1000);
    }

    #[test]
    fn the_arm_is_braked_unless_every_joint_has_an_enabled_drive() {
        let mut config = Config::paper_default();
        config.plant.q0_rad = vec![0.3, 0.2];
        config.plant.qd0_rad_s = vec![0.5, 0.0];
        let mut arm = HalcArm::from_config(&config).unwrap();
        assert!(arm.is_braked(), "braked from the start");
        assert_eq!(arm.velocity_rad_s(0), 0.5, "initial state from [plant]");
        for enabled in [&[false, false][..], &[true, false], &[true]] {
            arm.set_drives_enabled(enabled);
            arm.step(&[5.0, 5.0], 1e-3);
            assert_eq!(arm.state().q.as_slice(), &[0.3, 0.2], "{enabled:?}");
            assert_eq!(arm.state().qd.as_slice(), &[0.0, 0.0]);
        }
        arm.set_drives_enabled(&[true, true]);
        arm.step(&[0.0, 0.0], 1e-3);
        assert!(arm.position_rad(0) < 0.3, "released: falls under gravity");
        assert_eq!(arm.position_rad(5), 0.0);
    }

    #[test]
    fn in_a_ring_with_a_subdevice_missing_the_arm_stays_braked() {
        use crate::emulator::{build_ring, ArmChoice, BuildRingError, EmulatorConfig};
        let mut config = Config::paper_default();
        config.plant.q0_rad = vec![0.3, 0.2];
        let emulator = |subdevices| EmulatorConfig {
            subdevices,
            arm: ArmChoice::Halc(Box::new(config.clone())),
            ..EmulatorConfig::default()
        };
        assert!(matches!(
            build_ring(&emulator(3)),
            Err(BuildRingError::Arm(_))
        ));
        let mut ring = build_ring(&emulator(1)).unwrap();
        let held = ring.devices()[0].drive().position_counts();
        assert_ne!(held, 0, "at q0");
        for t in 0..=200u64 {
            ring.tick(t * 1_000_000);
        }
        assert_eq!(ring.devices()[0].drive().position_counts(), held);
        assert_eq!(ring.devices()[0].drive().velocity_counts_s(), 0);
    }
}
