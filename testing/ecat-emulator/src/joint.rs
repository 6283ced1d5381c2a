//! The mechanics behind the drives: the arm whose joints the drives move through their gears.
//!
//! The seam is the whole arm ([`ArmModel`]), not one joint, because an arm's dynamics couple
//! its joints (`M(q) qdd + C(q, qd) qd + g(q) = tau`); [`crate::halc_arm::HalcArm`] is halc's
//! arm. The default, [`IndependentJoints`], is one rigid joint with viscous friction per drive,
//! `J qdd = tau - b qd`, integrated semi-implicitly (no brake). Joint `i` belongs to the drive at ring
//! position `i`; a joint without a drive (a SubDevice missing from the ring) gets no torque.

/// The arm the drives move. Torques and states are on the joint (output) side of the gears.
pub trait ArmModel: Send {
    /// Number of joints.
    fn dof(&self) -> usize;
    /// Advances the arm by `dt_s` [s] under the joint torques `tau_nm` [Nm] (`dof()` of them).
    fn step(&mut self, tau_nm: &[f64], dt_s: f64);
    /// Which joints' drives are in CiA 402 Operation enabled (`dof()` entries; a joint without a
    /// drive is `false`), set before the `step` calls it holds for. The default ignores it.
    fn set_drives_enabled(&mut self, _enabled: &[bool]) {}
    /// Position of joint `joint` [rad].
    fn position_rad(&self, joint: usize) -> f64;
    /// Velocity of joint `joint` [rad/s].
    fn velocity_rad_s(&self, joint: usize) -> f64;
}

/// Uncoupled joints, each `J qdd = tau - b qd`.
#[derive(Debug, Clone, PartialEq)]
pub struct IndependentJoints {
    joints: Vec<InertiaDamping>,
}

impl IndependentJoints {
    /// `dof` equal joints at rest at 0 rad.
    pub fn new(
        dof: usize,
        inertia_kg_m2: f64,
        damping_nm_s_rad: f64,
    ) -> Result<Self, JointParamsError> {
        let joint = InertiaDamping::new(inertia_kg_m2, damping_nm_s_rad)?;
        Ok(Self {
            joints: vec![joint; dof],
        })
    }
}

impl ArmModel for IndependentJoints {
    fn dof(&self) -> usize {
        self.joints.len()
    }

    fn step(&mut self, tau_nm: &[f64], dt_s: f64) {
        for (joint, &tau) in self.joints.iter_mut().zip(tau_nm) {
            joint.step(tau, dt_s);
        }
    }

    fn position_rad(&self, joint: usize) -> f64 {
        self.joints.get(joint).map_or(0.0, |j| j.q_rad)
    }

    fn velocity_rad_s(&self, joint: usize) -> f64 {
        self.joints.get(joint).map_or(0.0, |j| j.qd_rad_s)
    }
}

/// `J qdd = tau - b qd`: inertia `J` [kg m^2] and viscous friction `b` [Nm s/rad].
#[derive(Debug, Clone, PartialEq)]
pub struct InertiaDamping {
    inertia_kg_m2: f64,
    damping_nm_s_rad: f64,
    q_rad: f64,
    qd_rad_s: f64,
}

/// Rejected parameters of [`InertiaDamping`].
#[derive(Debug, thiserror::Error, PartialEq)]
pub enum JointParamsError {
    /// The inertia must be finite and positive.
    #[error("joint inertia must be finite and > 0 kg m^2, got {0}")]
    Inertia(f64),
    /// The damping must be finite and not negative.
    #[error("joint damping must be finite and >= 0 Nm s/rad, got {0}")]
    Damping(f64),
}

impl InertiaDamping {
    /// A joint at rest at 0 rad.
    pub fn new(inertia_kg_m2: f64, damping_nm_s_rad: f64) -> Result<Self, JointParamsError> {
        if !(inertia_kg_m2.is_finite() && inertia_kg_m2 > 0.0) {
            return Err(JointParamsError::Inertia(inertia_kg_m2));
        }
        if !(damping_nm_s_rad.is_finite() && damping_nm_s_rad >= 0.0) {
            return Err(JointParamsError::Damping(damping_nm_s_rad));
        }
        Ok(Self {
            inertia_kg_m2,
            damping_nm_s_rad,
            q_rad: 0.0,
            qd_rad_s: 0.0,
        })
    }
}

impl InertiaDamping {
    /// Advances the joint by `dt_s` [s] under the torque `tau_nm` [Nm].
    pub fn step(&mut self, tau_nm: f64, dt_s: f64) {
        // Semi-implicit: the damping term is taken at the new velocity, stable for any dt.
        let j = self.inertia_kg_m2;
        self.qd_rad_s = (j * self.qd_rad_s + dt_s * tau_nm) / (j + dt_s * self.damping_nm_s_rad);
        self.q_rad += dt_s * self.qd_rad_s;
    }

    /// Position [rad].
    pub fn position_rad(&self) -> f64 {
        self.q_rad
    }

    /// Velocity [rad/s].
    pub fn velocity_rad_s(&self) -> f64 {
        self.qd_rad_s
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn constant_torque_approaches_the_terminal_velocity_tau_over_b() {
        let mut joint = InertiaDamping::new(0.01, 0.5).unwrap();
        for _ in 0..10_000 {
            joint.step(1.0, 1e-3);
        }
        assert!((joint.velocity_rad_s() - 2.0).abs() < 1e-6);
        assert!(joint.position_rad() > 0.0);
    }

    #[test]
    fn without_damping_the_motion_is_uniformly_accelerated() {
        let mut joint = InertiaDamping::new(2.0, 0.0).unwrap();
        for _ in 0..1000 {
            joint.step(4.0, 1e-3);
        }
        // qd = tau/J t = 2 rad/s, q ~ t^2 = 1 rad (first order in dt).
        assert!((joint.velocity_rad_s() - 2.0).abs() < 1e-9);
        assert!((joint.position_rad() - 1.0).abs() < 3e-3);
    }

    #[test]
    fn independent_joints_take_their_own_torques() {
        let mut arm = IndependentJoints::new(3, 0.1, 0.0).unwrap();
        arm.step(&[1.0, -1.0], 0.1);
        assert!(arm.velocity_rad_s(0) > 0.0);
        assert!(arm.velocity_rad_s(1) < 0.0);
        assert_eq!(
            arm.velocity_rad_s(2),
            0.0,
            "no torque for a joint without a drive"
        );
        assert_eq!(arm.position_rad(7), 0.0);
    }

    #[test]
    fn bad_parameters_are_rejected() {
        assert_eq!(
            InertiaDamping::new(0.0, 1.0),
            Err(JointParamsError::Inertia(0.0))
        );
        assert!(InertiaDamping::new(1.0, f64::NAN).is_err());
    }
}
