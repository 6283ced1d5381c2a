//! The simulated arm behind plant-sim: any [`ArmDynamics`] (the two-link arm with the config's true
//! parameters) integrated with classical RK4 under zero-order-hold torque, as a [`Drive`].
//!
//! One [`Drive::write`] call advances the arm by exactly one period with
//! [`Rk4::step`]`(model, state, tau, period_ns / 1e9, substeps)`: the same call, with the same
//! `dt` expression and sub-steps, in plant-sim as in `halc sim` ([`crate::sim::run_sim`], which
//! serves this arm in process), so their states are bit-identical for the same torques.
//!
//! While disabled (before the first `ENABLED` command, after torque-off, a fault or the watchdog)
//! the arm is *braked* by default: it holds its position with zero velocity, as a real arm's
//! holding brakes would; [`SimArm::with_brake`]`(false)` lets it move freely under zero torque
//! instead. A non-finite state (the dynamics blew up) is reported as
//! [`SIM_FAULT_NON_FINITE_STATE`] (by the write that produced it) and cannot be reset.

use std::num::NonZeroU32;

use super::{CycleTime, Drive, DriveFault};
use crate::config::Config;
use crate::experiment::ExperimentError;
use crate::model::{ArmDynamics, ArmState, PlantModel, Rk4};

/// [`DriveFault::code`] of a simulated arm whose state is no longer finite.
pub const SIM_FAULT_NON_FINITE_STATE: u32 = 1;

/// A simulated arm as a [`Drive`]; `SimArm` alone is one of the shipped [`PlantModel`]s.
#[derive(Debug, Clone)]
pub struct SimArm<M = PlantModel> {
    model: M,
    state: ArmState,
    rk4: Rk4,
    substeps: NonZeroU32,
    brake: bool,
    braked: bool,
}

impl SimArm {
    /// The arm of `[plant]`: true parameters (and payload), initial state `q0_rad` /
    /// `qd0_rad_s`, `substeps` RK4 steps per period; braked while disabled.
    pub fn from_config(config: &Config) -> Result<Self, ExperimentError> {
        let plant = &config.plant;
        let initial = ArmState::from_slices(&plant.q0_rad, &plant.qd0_rad_s);
        let substeps = NonZeroU32::new(plant.substeps).unwrap_or(NonZeroU32::MIN);
        Ok(Self::new(
            crate::experiment::plant_model(config)?,
            initial,
            substeps,
        ))
    }
}

impl<M: ArmDynamics> SimArm<M> {
    /// `model` starting at `initial`, integrated with `substeps` RK4 steps per period; braked
    /// while disabled.
    pub fn new(model: M, initial: ArmState, substeps: NonZeroU32) -> Self {
        Self {
            rk4: Rk4::new(model.dof()),
            model,
            state: initial,
            substeps,
            brake: true,
            braked: true,
        }
    }

    /// Whether the arm holds still while disabled (`true`, the default) or moves freely under
    /// zero torque (`false`).
    pub fn with_brake(mut self, brake: bool) -> Self {
        self.brake = brake;
        self
    }

    /// The current true state.
    pub fn state(&self) -> &ArmState {
        &self.state
    }

    /// The simulated model.
    pub fn model(&self) -> &M {
        &self.model
    }

    /// RK4 sub-steps per period.
    pub fn substeps(&self) -> NonZeroU32 {
        self.substeps
    }

    /// True while the brake holds the arm (disabled with the brake configured).
    pub fn is_braked(&self) -> bool {
        self.brake && self.braked
    }

    /// The fault of a non-finite state, if the state is not finite.
    pub fn fault(&self) -> Option<DriveFault> {
        (!self.state_is_finite()).then_some(DriveFault {
            code: SIM_FAULT_NON_FINITE_STATE,
        })
    }

    fn state_is_finite(&self) -> bool {
        self.state
            .q
            .iter()
            .chain(self.state.qd.iter())
            .all(|v| v.is_finite())
    }
}

impl<M: ArmDynamics> Drive for SimArm<M> {
    fn dof(&self) -> usize {
        self.model.dof()
    }

    fn read(&mut self, _time: &CycleTime, q: &mut [f64], qd: &mut [f64]) -> Result<(), DriveFault> {
        q.copy_from_slice(self.state.q.as_slice());
        qd.copy_from_slice(self.state.qd.as_slice());
        Ok(())
    }

    fn write(&mut self, time: &CycleTime, tau: &[f64]) -> Result<(), DriveFault> {
        if self.is_braked() {
            self.state.qd.fill(0.0);
        } else {
            // The same `dt` expression as `LoopConfig::period_s`, which the in-process sim uses.
            let dt_s = time.period_ns as f64 / 1e9;
            self.rk4
                .step(&self.model, &mut self.state, tau, dt_s, self.substeps);
        }
        match self.fault() {
            Some(fault) => Err(fault),
            None => Ok(()),
        }
    }

    fn enable(&mut self) -> Result<(), DriveFault> {
        if let Some(fault) = self.fault() {
            return Err(fault);
        }
        self.braked = false;
        Ok(())
    }

    fn disable(&mut self) -> Result<(), DriveFault> {
        self.braked = true;
        Ok(())
    }

    fn fault_reset(&mut self) -> Result<(), DriveFault> {
        match self.fault() {
            Some(fault) => Err(fault),
            None => Ok(()),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::Config;
    use crate::experiment::Experiment;
    use crate::sim::{run_sim, SimCycle};

    /// Runs the paper's closed loop in process for `seconds` and returns every cycle's measured
    /// state and torque, plus the final state.
    fn in_process(seconds: f64) -> (Vec<(ArmState, [f64; 2])>, ArmState) {
        let mut config = Config::paper_default();
        config.run.duration_s = seconds;
        let experiment = Experiment::new(&config).unwrap();
        let mut cycles = Vec::new();
        let out = run_sim(&experiment, &mut |c: &SimCycle<'_>| {
            cycles.push((c.plant.clone(), [c.record().tau[0], c.record().tau[1]]));
        })
        .unwrap();
        (cycles, out.final_state)
    }

    fn at(period_ns: u64) -> CycleTime {
        CycleTime {
            now_ns: 0,
            period_ns,
        }
    }

    fn assert_bits(a: &ArmState, b: &ArmState, k: usize) {
        for j in 0..2 {
            assert_eq!(a.q[j].to_bits(), b.q[j].to_bits(), "q[{j}] at cycle {k}");
            assert_eq!(a.qd[j].to_bits(), b.qd[j].to_bits(), "qd[{j}] at cycle {k}");
        }
    }

    #[test]
    fn fed_the_in_process_torques_it_reproduces_run_sim_bit_for_bit() {
        let (cycles, final_state) = in_process(5.0);
        assert_eq!(cycles.len(), 5000);
        let config = Config::paper_default();
        let mut arm = SimArm::from_config(&config).unwrap();
        arm.enable().unwrap();
        let period_ns = config.control_loop.period_ns;
        for (k, (state, tau)) in cycles.iter().enumerate() {
            assert_bits(arm.state(), state, k);
            arm.write(&at(period_ns), tau).unwrap();
        }
        assert_bits(arm.state(), &final_state, cycles.len());
        // The run moved the arm: the comparison is not of two resting states.
        assert!(final_state.q.amax() > 0.1);
    }

    #[test]
    fn with_several_substeps_it_still_matches_run_sim_with_the_same_substeps() {
        let mut config = Config::paper_default();
        config.run.duration_s = 1.0;
        config.plant.substeps = 4;
        let experiment = Experiment::new(&config).unwrap();
        assert_eq!(experiment.substeps().get(), 4);
        let mut taus = Vec::new();
        let out = run_sim(&experiment, &mut |c: &SimCycle<'_>| {
            taus.push([c.record().tau[0], c.record().tau[1]]);
        })
        .unwrap();
        let mut arm = SimArm::from_config(&config).unwrap();
        assert_eq!(arm.substeps().get(), 4);
        arm.enable().unwrap();
        for tau in &taus {
            arm.write(&at(config.control_loop.period_ns), tau).unwrap();
        }
        assert_bits(arm.state(), &out.final_state, taus.len());
    }

    #[test]
    fn the_initial_state_comes_from_the_config() {
        let mut config = Config::paper_default();
        config.plant.q0_rad = vec![0.25, -0.5];
        config.plant.qd0_rad_s = vec![0.125, 1.0];
        let mut arm = SimArm::from_config(&config).unwrap();
        let (mut q, mut qd) = ([0.0; 2], [0.0; 2]);
        arm.read(&at(1_000_000), &mut q, &mut qd).unwrap();
        assert_eq!((q, qd), ([0.25, -0.5], [0.125, 1.0]));
        assert_eq!(arm.dof(), 2);
    }

    #[test]
    fn a_disabled_arm_is_braked_and_a_free_one_falls_under_gravity() {
        let mut config = Config::paper_default();
        config.plant.q0_rad = vec![0.3, 0.2];
        let mut braked = SimArm::from_config(&config).unwrap();
        let mut free = SimArm::from_config(&config).unwrap().with_brake(false);
        for _ in 0..100 {
            braked.write(&at(1_000_000), &[0.0, 0.0]).unwrap();
            free.write(&at(1_000_000), &[0.0, 0.0]).unwrap();
        }
        assert!(braked.is_braked());
        assert_eq!(braked.state().q.as_slice(), &[0.3, 0.2]);
        assert_eq!(braked.state().qd.as_slice(), &[0.0, 0.0]);
        assert!(free.state().q[0] < 0.3 - 1e-3, "{:?}", free.state());

        // Enabling releases the brake; disabling engages it again and stops the arm.
        braked.enable().unwrap();
        braked.write(&at(1_000_000), &[0.0, 0.0]).unwrap();
        assert!(braked.state().q[0] < 0.3);
        braked.disable().unwrap();
        let held = braked.state().q.clone();
        braked.write(&at(1_000_000), &[1.0, 1.0]).unwrap();
        assert_eq!(braked.state().q, held);
        assert_eq!(braked.state().qd.amax(), 0.0);
    }

    #[test]
    fn a_non_finite_state_is_a_fault_that_cannot_be_reset_or_enabled() {
        let mut config = Config::paper_default();
        config.plant.q0_rad = vec![f64::NAN, 0.0];
        let mut arm = SimArm::from_config(&config).unwrap();
        let fault = Some(DriveFault {
            code: SIM_FAULT_NON_FINITE_STATE,
        });
        assert_eq!(arm.fault(), fault);
        assert_eq!(arm.fault_reset().err(), fault);
        assert_eq!(arm.enable().err(), fault);
        assert_eq!(arm.write(&at(1_000_000), &[0.0, 0.0]).err(), fault);
        assert!(SimArm::from_config(&Config::paper_default())
            .unwrap()
            .fault()
            .is_none());
    }
}
