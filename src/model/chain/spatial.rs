//! Spatial (6-D) vectors for rigid-body algorithms, angular part first, in body coordinates.
//! All types are `Copy` and stack-only: the algorithms over them never allocate.

use nalgebra::{Matrix3, Vector3};

/// A spatial motion vector (angular velocity, velocity of the frame's origin) or acceleration.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Motion {
    /// Angular part.
    pub ang: Vector3<f64>,
    /// Linear part (of the point at the frame's origin).
    pub lin: Vector3<f64>,
}

/// A spatial force (moment about the frame's origin, force).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Force {
    /// Moment about the frame's origin.
    pub ang: Vector3<f64>,
    /// Force.
    pub lin: Vector3<f64>,
}

impl Motion {
    /// Zero motion.
    pub fn zero() -> Self {
        Self::default()
    }

    /// `self x m` (motion cross product).
    pub fn cross(&self, m: &Motion) -> Motion {
        Motion {
            ang: self.ang.cross(&m.ang),
            lin: self.ang.cross(&m.lin) + self.lin.cross(&m.ang),
        }
    }

    /// `self x* f` (force cross product).
    pub fn cross_force(&self, f: &Force) -> Force {
        Force {
            ang: self.ang.cross(&f.ang) + self.lin.cross(&f.lin),
            lin: self.ang.cross(&f.lin),
        }
    }

    /// `self * s`.
    pub fn scaled(&self, s: f64) -> Motion {
        Motion {
            ang: self.ang * s,
            lin: self.lin * s,
        }
    }

    /// `self + m`.
    pub fn add(&self, m: &Motion) -> Motion {
        Motion {
            ang: self.ang + m.ang,
            lin: self.lin + m.lin,
        }
    }

    /// The power `self . f`.
    pub fn dot(&self, f: &Force) -> f64 {
        self.ang.dot(&f.ang) + self.lin.dot(&f.lin)
    }
}

impl Force {
    /// `self + f`.
    pub fn add(&self, f: &Force) -> Force {
        Force {
            ang: self.ang + f.ang,
            lin: self.lin + f.lin,
        }
    }

    /// `self * s`.
    pub fn scaled(&self, s: f64) -> Force {
        Force {
            ang: self.ang * s,
            lin: self.lin * s,
        }
    }
}

/// The placement of a child frame in its parent: `rot` is the child's axes in parent
/// coordinates, `trans` the child's origin in parent coordinates.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Placement {
    /// Rotation parent <- child.
    pub rot: Matrix3<f64>,
    /// Child origin in the parent frame.
    pub trans: Vector3<f64>,
}

impl Placement {
    /// The identity.
    pub fn identity() -> Self {
        Self {
            rot: Matrix3::identity(),
            trans: Vector3::zeros(),
        }
    }

    /// `self * child`: the placement of `child`'s frame (given in this placement's child frame)
    /// in this placement's parent.
    pub fn then(&self, child: &Placement) -> Placement {
        Placement {
            rot: self.rot * child.rot,
            trans: self.trans + self.rot * child.trans,
        }
    }

    /// A motion in parent coordinates, expressed in child coordinates.
    pub fn motion_to_child(&self, m: &Motion) -> Motion {
        let tr = self.rot.transpose();
        Motion {
            ang: tr * m.ang,
            lin: tr * (m.lin + m.ang.cross(&self.trans)),
        }
    }

    /// A force in child coordinates, expressed in parent coordinates.
    pub fn force_to_parent(&self, f: &Force) -> Force {
        let lin = self.rot * f.lin;
        Force {
            ang: self.rot * f.ang + self.trans.cross(&lin),
            lin,
        }
    }

    /// A point in child coordinates, in parent coordinates.
    pub fn point_to_parent(&self, p: &Vector3<f64>) -> Vector3<f64> {
        self.rot * p + self.trans
    }
}

/// Number of standard inertial parameters of one body.
pub const BODY_PARAMETERS: usize = 10;

/// A body's standard inertial parameters in Pinocchio's order and frame:
/// `[m, m c_x, m c_y, m c_z, I_xx, I_xy, I_yy, I_xz, I_yz, I_zz]`, the inertia about the body
/// frame's origin, in that frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BodyInertia(pub [f64; BODY_PARAMETERS]);

impl BodyInertia {
    /// Mass `m`, centre of mass `c` and the inertia `i_c` about the centre of mass (all in the
    /// body frame).
    pub fn from_mass_com_inertia(m: f64, c: &Vector3<f64>, i_c: &Matrix3<f64>) -> Self {
        let i_o = i_c + (Matrix3::identity() * c.norm_squared() - c * c.transpose()) * m;
        BodyInertia([
            m,
            m * c.x,
            m * c.y,
            m * c.z,
            i_o[(0, 0)],
            i_o[(0, 1)],
            i_o[(1, 1)],
            i_o[(0, 2)],
            i_o[(1, 2)],
            i_o[(2, 2)],
        ])
    }

    /// Mass.
    pub fn mass(&self) -> f64 {
        self.0[0]
    }

    /// First moment `m c`.
    pub fn first_moment(&self) -> Vector3<f64> {
        Vector3::new(self.0[1], self.0[2], self.0[3])
    }

    /// Rotational inertia about the frame's origin.
    pub fn rotational(&self) -> Matrix3<f64> {
        let p = &self.0;
        Matrix3::new(p[4], p[5], p[7], p[5], p[6], p[8], p[7], p[8], p[9])
    }

    /// The centre of mass (the origin for a massless body).
    pub fn com(&self) -> Vector3<f64> {
        if self.mass() > 0.0 {
            self.first_moment() / self.mass()
        } else {
            Vector3::zeros()
        }
    }

    /// The rotational inertia about the centre of mass.
    pub fn rotational_about_com(&self) -> Matrix3<f64> {
        let c = self.com();
        self.rotational()
            - (Matrix3::identity() * c.norm_squared() - c * c.transpose()) * self.mass()
    }

    /// `I m`: the momentum of motion `m`.
    pub fn apply(&self, m: &Motion) -> Force {
        let h = self.first_moment();
        Force {
            ang: self.rotational() * m.ang + h.cross(&m.lin),
            lin: m.lin * self.mass() - h.cross(&m.ang),
        }
    }

    /// This body seen from a parent frame in which it is placed at `at`.
    pub fn in_parent(&self, at: &Placement) -> BodyInertia {
        let c = at.point_to_parent(&self.com());
        let i_c = at.rot * self.rotational_about_com() * at.rot.transpose();
        BodyInertia::from_mass_com_inertia(self.mass(), &c, &i_c)
    }

    /// The sum of two bodies in one frame.
    pub fn plus(&self, other: &BodyInertia) -> BodyInertia {
        let mut p = self.0;
        for (a, b) in p.iter_mut().zip(other.0.iter()) {
            *a += b;
        }
        BodyInertia(p)
    }
}

/// The 6 x 10 matrix `Phi(m)` with `I m = Phi(m) pi` for every parameter vector `pi`; columns
/// in [`BodyInertia`]'s order, as forces.
pub fn momentum_regressor(m: &Motion) -> [Force; BODY_PARAMETERS] {
    let (w, u) = (m.ang, m.lin);
    let f = |ang: [f64; 3], lin: [f64; 3]| Force {
        ang: Vector3::from(ang),
        lin: Vector3::from(lin),
    };
    [
        // m
        f([0.0, 0.0, 0.0], [u.x, u.y, u.z]),
        // h_x, h_y, h_z: ang += h x u, lin += w x h
        f([0.0, -u.z, u.y], [0.0, w.z, -w.y]),
        f([u.z, 0.0, -u.x], [-w.z, 0.0, w.x]),
        f([-u.y, u.x, 0.0], [w.y, -w.x, 0.0]),
        // I_xx, I_xy, I_yy, I_xz, I_yz, I_zz
        f([w.x, 0.0, 0.0], [0.0; 3]),
        f([w.y, w.x, 0.0], [0.0; 3]),
        f([0.0, w.y, 0.0], [0.0; 3]),
        f([w.z, 0.0, w.x], [0.0; 3]),
        f([0.0, w.z, w.y], [0.0; 3]),
        f([0.0, 0.0, w.z], [0.0; 3]),
    ]
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::Rotation3;

    fn inertia() -> BodyInertia {
        let i_c = Matrix3::new(0.3, 0.01, -0.02, 0.01, 0.2, 0.015, -0.02, 0.015, 0.25);
        BodyInertia::from_mass_com_inertia(2.5, &Vector3::new(0.1, -0.2, 0.3), &i_c)
    }

    #[test]
    fn the_momentum_regressor_times_the_parameters_is_the_momentum() {
        let i = inertia();
        let m = Motion {
            ang: Vector3::new(0.3, -1.2, 0.7),
            lin: Vector3::new(-0.4, 0.9, 1.1),
        };
        let phi = momentum_regressor(&m);
        let mut sum = Force::default();
        for (col, p) in phi.iter().zip(i.0.iter()) {
            sum = sum.add(&col.scaled(*p));
        }
        let direct = i.apply(&m);
        assert!((sum.ang - direct.ang).norm() < 1e-14 && (sum.lin - direct.lin).norm() < 1e-14);
    }

    #[test]
    fn power_is_invariant_under_a_change_of_frame() {
        let x = Placement {
            rot: *Rotation3::from_euler_angles(0.3, -0.5, 1.1).matrix(),
            trans: Vector3::new(0.2, -0.7, 0.4),
        };
        let m = Motion {
            ang: Vector3::new(0.3, -1.2, 0.7),
            lin: Vector3::new(-0.4, 0.9, 1.1),
        };
        let f = Force {
            ang: Vector3::new(1.0, 2.0, -0.5),
            lin: Vector3::new(-3.0, 0.25, 0.75),
        };
        // m in parent, f in child: m_child . f_child == m_parent . f_parent
        let p1 = x.motion_to_child(&m).dot(&f);
        let p2 = m.dot(&x.force_to_parent(&f));
        assert!((p1 - p2).abs() < 1e-13, "{p1} vs {p2}");
    }

    #[test]
    fn moving_an_inertia_to_a_parent_frame_keeps_mass_and_kinetic_energy() {
        let i = inertia();
        let x = Placement {
            rot: *Rotation3::from_euler_angles(-0.4, 0.2, 0.9).matrix(),
            trans: Vector3::new(0.5, 0.1, -0.3),
        };
        let ip = i.in_parent(&x);
        // A motion in parent coordinates has the same kinetic energy with either description.
        let m = Motion {
            ang: Vector3::new(0.2, 0.4, -0.6),
            lin: Vector3::new(1.0, -0.5, 0.3),
        };
        let mc = x.motion_to_child(&m);
        let e_child = mc.dot(&i.apply(&mc));
        let e_parent = m.dot(&ip.apply(&m));
        assert!((ip.mass() - i.mass()).abs() < 1e-15);
        assert!(
            (e_child - e_parent).abs() < 1e-12,
            "{e_child} vs {e_parent}"
        );
    }
}
