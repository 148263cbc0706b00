//! The trigonometry of one arm configuration, computed once for every term that needs it.
//!
//! Kinematics (forward, joint positions, Jacobian) and dynamics (M, C, g, the links'
//! centres of mass) all take sines and cosines of the same angles: the absolute link
//! angles φ_k = θ1 + … + θk, and for N(φ) the differences φ_l − φ_k. A plant step asks
//! for most of them at the same θ; a [`Posture`] evaluates each angle's sine and cosine
//! once. Every function that takes a `Posture` gives the same numbers, to the bit, as
//! its θ-taking twin (tested), because it is the same formula on the same sines.

use nalgebra::Vector3;

/// Sine and cosine of one angle.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct SinCos {
    pub sin: f64,
    pub cos: f64,
}

impl SinCos {
    fn of(angle_rad: f64) -> Self {
        let (sin, cos) = angle_rad.sin_cos();
        Self { sin, cos }
    }
}

/// The absolute link angles φ = [θ1, θ1 + θ2, θ1 + θ2 + θ3] and their sines and cosines.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct LinkAngles {
    pub phi: [f64; 3],
    pub trig: [SinCos; 3],
}

impl LinkAngles {
    pub fn of(theta: &Vector3<f64>) -> Self {
        let p1 = theta[0];
        let p2 = p1 + theta[1];
        let p3 = p2 + theta[2];
        Self {
            phi: [p1, p2, p3],
            trig: [SinCos::of(p1), SinCos::of(p2), SinCos::of(p3)],
        }
    }
}

/// One arm configuration θ with the sines and cosines its model terms need.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Posture {
    theta: Vector3<f64>,
    pub(crate) links: LinkAngles,
    /// φ_l − φ_k for (1,2), (1,3), (2,3): θ2, θ2 + θ3, θ3.
    pub(crate) relative: [SinCos; 3],
}

impl Posture {
    /// The posture at joint angles `theta` (rad).
    pub fn new(theta: &Vector3<f64>) -> Self {
        Self {
            theta: *theta,
            links: LinkAngles::of(theta),
            relative: [
                SinCos::of(theta[1]),
                SinCos::of(theta[1] + theta[2]),
                SinCos::of(theta[2]),
            ],
        }
    }

    /// The joint angles θ (rad).
    pub fn theta(&self) -> &Vector3<f64> {
        &self.theta
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::{ExcavatorModel, MachineParams};

    fn postures() -> Vec<Vector3<f64>> {
        let mut v = Vec::new();
        for i in 0..7 {
            for j in 0..7 {
                let t = f64::from(i * 7 + j);
                v.push(Vector3::new(
                    -0.6 + 0.2 * f64::from(i),
                    -2.6 + 0.3 * f64::from(j),
                    -2.0 + 0.057 * t,
                ));
            }
        }
        v
    }

    /// Bit-identity is what lets the plant share a posture without changing a result.
    #[test]
    fn every_posture_term_is_its_theta_twin_to_the_bit() {
        let params = MachineParams::embedded_default().expect("embedded config");
        let mut model = ExcavatorModel::new(&params).expect("model");
        model
            .dynamics
            .set_payload(2500.0, 0.8, 0.3)
            .expect("payload");
        let (k, d) = (&model.kinematics, &model.dynamics);
        let theta_dot = Vector3::new(0.3, -0.7, 0.9);
        for theta in postures() {
            let p = Posture::new(&theta);
            assert_eq!(p.theta(), &theta);
            assert_eq!(k.forward_at(&p), k.forward(&theta));
            assert_eq!(k.joint_positions_at(&p), k.joint_positions(&theta));
            assert_eq!(k.jacobian_at(&p), k.jacobian(&theta));
            assert_eq!(d.gravity_torque_at(&p), d.gravity_torque(&theta));
            assert_eq!(d.link_com_positions_at(&p), d.link_com_positions_m(&theta));
            assert_eq!(
                d.mass_and_coriolis_at(&p, &theta_dot),
                d.mass_and_coriolis(&theta, &theta_dot)
            );
            assert_eq!(d.at_posture(&p, &theta_dot), d.at(&theta, &theta_dot));
            // And the θ-twins are the textbook formulas, not merely each other.
            let phi2 = theta[0] + theta[1];
            assert_eq!(
                k.joint_positions(&theta).bucket_pin_m.x,
                k.boom_length_m * theta[0].cos() + k.arm_length_m * phi2.cos()
            );
        }
    }
}
