//! The mechanics behind one emulated drive: a joint driven by the motor through a gear.
//!
//! A seam ([`JointModel`]) so a later session can plug halc's arm dynamics in; the default is a
//! rigid joint with viscous friction, `J qdd = tau - b qd`, integrated semi-implicitly.

/// The joint a drive moves. Torques and states are on the joint (output) side of the gear.
pub trait JointModel: Send {
    /// Advances the joint by `dt_s` [s] under the joint torque `tau_nm` [Nm].
    fn step(&mut self, tau_nm: f64, dt_s: f64);
    /// Joint position [rad].
    fn position_rad(&self) -> f64;
    /// Joint velocity [rad/s].
    fn velocity_rad_s(&self) -> f64;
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

impl JointModel for InertiaDamping {
    fn step(&mut self, tau_nm: f64, dt_s: f64) {
        // Semi-implicit: the damping term is taken at the new velocity, stable for any dt.
        let j = self.inertia_kg_m2;
        self.qd_rad_s = (j * self.qd_rad_s + dt_s * tau_nm) / (j + dt_s * self.damping_nm_s_rad);
        self.q_rad += dt_s * self.qd_rad_s;
    }

    fn position_rad(&self) -> f64 {
        self.q_rad
    }

    fn velocity_rad_s(&self) -> f64 {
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
    fn bad_parameters_are_rejected() {
        assert_eq!(
            InertiaDamping::new(0.0, 1.0),
            Err(JointParamsError::Inertia(0.0))
        );
        assert!(InertiaDamping::new(1.0, f64::NAN).is_err());
    }
}
