//! Rigid-body dynamics of the three planar links (thesis eq. 2.1):
//! M(θ)θ̈ + C(θ,θ̇)θ̇ + g(θ) + F_s tanh(θ̇/ε) + F_v θ̇ = τ_u + τ_ext.
//!
//! Links are general planar bodies: mass, centre of mass along *and* across the link,
//! inertia about the centre of mass. The kinetic energy is written in the absolute link
//! angles φ_k = θ1 + … + θk, where its matrix N(φ) has the closed form
//! N_kk = const, N_kl = P_kl cos(φ_l − φ_k) + Q_kl sin(φ_l − φ_k) (k < l), and mapped to
//! the relative joint angles by M(θ) = Sᵀ N S with S the lower-triangular matrix of ones.
//! C is built from the Christoffel symbols of M, so Ṁ − 2C is skew-symmetric (the
//! momentum observer of thesis §2.3 relies on it). The sign() of Coulomb friction is
//! smoothed as tanh(θ̇/ε), ε = `dynamics.coulomb_smoothing_rad_s` (0.05 rad/s in the
//! reference config, well below digging speeds of 0.2–1 rad/s).

use nalgebra::{Matrix3, Vector2, Vector3};

use crate::Joint;
use crate::params::{LinkParams, MachineParams};
use crate::posture::{LinkAngles, Posture, SinCos};

/// Inertial parameters of one link in its own frame (origin at its proximal pin, "along"
/// towards the next pin or the tip, "across" 90° counter-clockwise from it).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LinkInertia {
    /// Mass (kg).
    pub mass_kg: f64,
    /// Centre of mass along the link (m).
    pub com_along_m: f64,
    /// Centre of mass across the link (m).
    pub com_across_m: f64,
    /// Moment of inertia about the centre of mass (kg·m²).
    pub inertia_com_kgm2: f64,
}

impl LinkInertia {
    /// The inertia of a link's parameters.
    pub fn from_params(p: &LinkParams) -> Self {
        Self {
            mass_kg: p.mass_kg,
            com_along_m: p.com_along_m,
            com_across_m: p.com_across_m,
            inertia_com_kgm2: p.inertia_com_kgm2,
        }
    }

    /// This link rigidly joined with a point mass at (along, across) in the link frame
    /// (parallel-axis theorem). A zero mass returns the link unchanged.
    pub fn with_point_mass(&self, mass_kg: f64, along_m: f64, across_m: f64) -> Self {
        let m = self.mass_kg + mass_kg;
        if mass_kg == 0.0 || m <= 0.0 {
            return *self;
        }
        let ca = (self.mass_kg * self.com_along_m + mass_kg * along_m) / m;
        let cc = (self.mass_kg * self.com_across_m + mass_kg * across_m) / m;
        let d2 = |a: f64, c: f64| (a - ca).powi(2) + (c - cc).powi(2);
        Self {
            mass_kg: m,
            com_along_m: ca,
            com_across_m: cc,
            inertia_com_kgm2: self.inertia_com_kgm2
                + self.mass_kg * d2(self.com_along_m, self.com_across_m)
                + mass_kg * d2(along_m, across_m),
        }
    }
}

/// Friction of one joint: τ_μ = F_s tanh(θ̇/ε) + F_v θ̇.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct JointFriction {
    /// Coulomb friction torque F_s (N·m).
    pub coulomb_nm: f64,
    /// Viscous coefficient F_v (N·m·s/rad).
    pub viscous_nm_s_per_rad: f64,
}

/// The dynamics cannot be evaluated.
#[derive(Debug, Clone, Copy, PartialEq, thiserror::Error)]
pub enum DynamicsError {
    /// M(θ) failed its Cholesky factorisation (bad inertia, or NaN angles).
    #[error("mass matrix is not symmetric positive definite")]
    NotPositiveDefinite,
    /// The joint acceleration came out NaN or infinite (non-finite input).
    #[error("joint acceleration is not finite")]
    NotFinite,
    /// A payload mass was negative or not finite.
    #[error("payload mass {mass_kg} kg must be finite and ≥ 0")]
    InvalidPayload {
        /// The refused mass (kg).
        mass_kg: f64,
    },
}

/// Constants of M and g that depend only on the link parameters.
#[derive(Debug, Clone, Copy, PartialEq)]
struct Terms {
    /// N_kk.
    n_diag: [f64; 3],
    /// (P, Q) of N_12, N_13, N_23.
    pq: [(f64, f64); 3],
    /// V = g Σ (G_k sin φ_k + H_k cos φ_k).
    g_sin: [f64; 3],
    h_cos: [f64; 3],
}

/// S: φ = S θ.
const S: Matrix3<f64> = Matrix3::new(1.0, 0.0, 0.0, 1.0, 1.0, 0.0, 1.0, 1.0, 1.0);

/// The rigid-body model of eq. 2.1 for boom, arm and bucket (plus payload).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ArmDynamics {
    boom_length_m: f64,
    arm_length_m: f64,
    /// Effective links (the bucket includes the payload).
    links: [LinkInertia; 3],
    empty_bucket: LinkInertia,
    payload_kg: f64,
    friction: [JointFriction; 3],
    coulomb_smoothing_rad_s: f64,
    gravity_mps2: f64,
    terms: Terms,
}

/// The terms of eq. 2.1 at one (θ, θ̇) ([`ArmDynamics::at`]): what every step from that
/// state shares, whatever torque it is given.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DynamicsAt {
    /// M(θ) (kg·m²).
    pub mass: Matrix3<f64>,
    /// C(θ, θ̇) (kg·m²/s).
    pub coriolis: Matrix3<f64>,
    /// g(θ) (N·m).
    pub gravity: Vector3<f64>,
    /// τ_μ(θ̇) (N·m).
    pub friction: Vector3<f64>,
    /// M's Cholesky factor as nalgebra keeps it (its strict upper triangle is garbage),
    /// or `None` when M is not positive definite: a plant step solves with one M two or
    /// three times.
    mass_factor: Option<Matrix3<f64>>,
}

impl DynamicsAt {
    /// The terms from their parts, M factorised once.
    fn new(
        mass: Matrix3<f64>,
        coriolis: Matrix3<f64>,
        gravity: Vector3<f64>,
        friction: Vector3<f64>,
    ) -> Self {
        Self {
            mass,
            coriolis,
            gravity,
            friction,
            mass_factor: mass.cholesky().map(|c| c.unpack_dirty()),
        }
    }
}

impl ArmDynamics {
    /// A model from raw values (not validated: positive masses and inertias make M
    /// positive definite; other values are the caller's responsibility).
    pub fn new(
        boom_length_m: f64,
        arm_length_m: f64,
        links: [LinkInertia; 3],
        friction: [JointFriction; 3],
        coulomb_smoothing_rad_s: f64,
        gravity_mps2: f64,
    ) -> Self {
        let mut d = Self {
            boom_length_m,
            arm_length_m,
            links,
            empty_bucket: links[2],
            payload_kg: 0.0,
            friction,
            coulomb_smoothing_rad_s,
            gravity_mps2,
            terms: Terms {
                n_diag: [0.0; 3],
                pq: [(0.0, 0.0); 3],
                g_sin: [0.0; 3],
                h_cos: [0.0; 3],
            },
        };
        d.terms = d.compute_terms();
        d
    }

    /// The model of the (validated) parameters, with an empty bucket.
    pub fn from_params(p: &MachineParams) -> Self {
        let link = |j: Joint| LinkInertia::from_params(p.links.get(j));
        let fr = |j: Joint| {
            let q = p.joints.get(j);
            JointFriction {
                coulomb_nm: q.coulomb_friction_nm,
                viscous_nm_s_per_rad: q.viscous_friction_nm_s_per_rad,
            }
        };
        Self::new(
            p.links.boom.length_m,
            p.links.arm.length_m,
            [link(Joint::Boom), link(Joint::Arm), link(Joint::Bucket)],
            [fr(Joint::Boom), fr(Joint::Arm), fr(Joint::Bucket)],
            p.dynamics.coulomb_smoothing_rad_s,
            p.dynamics.gravity_mps2,
        )
    }

    /// Puts a payload (a point mass at (along, across) in the bucket frame) in the
    /// bucket, replacing any previous one. `mass_kg = 0` empties it.
    pub fn set_payload(
        &mut self,
        mass_kg: f64,
        com_along_m: f64,
        com_across_m: f64,
    ) -> Result<(), DynamicsError> {
        if !(mass_kg.is_finite()
            && mass_kg >= 0.0
            && com_along_m.is_finite()
            && com_across_m.is_finite())
        {
            return Err(DynamicsError::InvalidPayload { mass_kg });
        }
        self.payload_kg = mass_kg;
        self.links[2] = self
            .empty_bucket
            .with_point_mass(mass_kg, com_along_m, com_across_m);
        self.terms = self.compute_terms();
        Ok(())
    }

    /// The payload currently in the bucket (kg).
    pub fn payload_kg(&self) -> f64 {
        self.payload_kg
    }

    /// The effective links (the bucket entry includes the payload).
    pub fn links(&self) -> &[LinkInertia; 3] {
        &self.links
    }

    /// Joint friction parameters.
    pub fn friction(&self) -> &[JointFriction; 3] {
        &self.friction
    }

    /// Replaces the friction parameters (e.g. zero for energy checks).
    pub fn set_friction(&mut self, friction: [JointFriction; 3]) {
        self.friction = friction;
    }

    /// Gravitational acceleration (m/s²).
    pub fn gravity_mps2(&self) -> f64 {
        self.gravity_mps2
    }

    fn compute_terms(&self) -> Terms {
        let [b, a, k] = self.links;
        let (l1, l2) = (self.boom_length_m, self.arm_length_m);
        let sq = |x: &LinkInertia| x.com_along_m.powi(2) + x.com_across_m.powi(2);
        Terms {
            n_diag: [
                b.mass_kg * sq(&b) + b.inertia_com_kgm2 + (a.mass_kg + k.mass_kg) * l1 * l1,
                a.mass_kg * sq(&a) + a.inertia_com_kgm2 + k.mass_kg * l2 * l2,
                k.mass_kg * sq(&k) + k.inertia_com_kgm2,
            ],
            pq: [
                (
                    l1 * (a.mass_kg * a.com_along_m + k.mass_kg * l2),
                    -l1 * a.mass_kg * a.com_across_m,
                ),
                (
                    l1 * k.mass_kg * k.com_along_m,
                    -l1 * k.mass_kg * k.com_across_m,
                ),
                (
                    l2 * k.mass_kg * k.com_along_m,
                    -l2 * k.mass_kg * k.com_across_m,
                ),
            ],
            g_sin: [
                b.mass_kg * b.com_along_m + (a.mass_kg + k.mass_kg) * l1,
                a.mass_kg * a.com_along_m + k.mass_kg * l2,
                k.mass_kg * k.com_along_m,
            ],
            h_cos: [
                b.mass_kg * b.com_across_m,
                a.mass_kg * a.com_across_m,
                k.mass_kg * k.com_across_m,
            ],
        }
    }

    /// N(φ) in absolute angles and its partials along θ2 and θ3 (∂/∂θ1 = 0).
    fn absolute_inertia(&self, posture: &Posture) -> (Matrix3<f64>, Matrix3<f64>, Matrix3<f64>) {
        let t = &self.terms;
        let mut off = [0.0; 3];
        let mut doff = [0.0; 3];
        for i in 0..3 {
            let (p, q) = t.pq[i];
            // φ_l − φ_k for (1,2), (1,3), (2,3).
            let SinCos { sin: s, cos: c } = posture.relative[i];
            off[i] = p * c + q * s;
            doff[i] = -p * s + q * c;
        }
        let sym = |d: [f64; 3], o: [f64; 3]| {
            Matrix3::new(d[0], o[0], o[1], o[0], d[1], o[2], o[1], o[2], d[2])
        };
        let n = sym(t.n_diag, off);
        let dn2 = sym([0.0; 3], [doff[0], doff[1], 0.0]);
        let dn3 = sym([0.0; 3], [0.0, doff[1], doff[2]]);
        (n, dn2, dn3)
    }

    /// Mass (inertia) matrix M(θ), symmetric positive definite (kg·m²).
    pub fn mass_matrix(&self, theta: &Vector3<f64>) -> Matrix3<f64> {
        let (n, _, _) = self.absolute_inertia(&Posture::new(theta));
        S.transpose() * n * S
    }

    /// ∂M/∂θ_i for i = 1, 2, 3, from [`Self::absolute_inertia`]'s derivatives.
    fn mass_matrix_partials_of(dn2: &Matrix3<f64>, dn3: &Matrix3<f64>) -> [Matrix3<f64>; 3] {
        [
            Matrix3::zeros(),
            S.transpose() * dn2 * S,
            S.transpose() * dn3 * S,
        ]
    }

    /// C(θ, θ̇) from ∂M/∂θ.
    fn coriolis_of(dm: &[Matrix3<f64>; 3], theta_dot: &Vector3<f64>) -> Matrix3<f64> {
        Matrix3::from_fn(|k, j| {
            (0..3)
                .map(|i| 0.5 * (dm[i][(k, j)] + dm[j][(k, i)] - dm[k][(i, j)]) * theta_dot[i])
                .sum()
        })
    }

    /// Coriolis/centripetal matrix from the Christoffel symbols of M:
    /// C_kj = Σ_i ½(∂M_kj/∂θ_i + ∂M_ki/∂θ_j − ∂M_ij/∂θ_k) θ̇_i, so Ṁ − 2C is skew-symmetric
    /// (kg·m²/s).
    pub fn coriolis_matrix(&self, theta: &Vector3<f64>, theta_dot: &Vector3<f64>) -> Matrix3<f64> {
        let (_, dn2, dn3) = self.absolute_inertia(&Posture::new(theta));
        Self::coriolis_of(&Self::mass_matrix_partials_of(&dn2, &dn3), theta_dot)
    }

    /// M(θ) and C(θ, θ̇) together, from one evaluation of the configuration's
    /// trigonometry (the same numbers as [`Self::mass_matrix`] and
    /// [`Self::coriolis_matrix`]).
    pub fn mass_and_coriolis(
        &self,
        theta: &Vector3<f64>,
        theta_dot: &Vector3<f64>,
    ) -> (Matrix3<f64>, Matrix3<f64>) {
        self.mass_and_coriolis_at(&Posture::new(theta), theta_dot)
    }

    /// [`Self::mass_and_coriolis`] at a [`Posture`].
    pub fn mass_and_coriolis_at(
        &self,
        posture: &Posture,
        theta_dot: &Vector3<f64>,
    ) -> (Matrix3<f64>, Matrix3<f64>) {
        let (n, dn2, dn3) = self.absolute_inertia(posture);
        let mass = S.transpose() * n * S;
        let coriolis = Self::coriolis_of(&Self::mass_matrix_partials_of(&dn2, &dn3), theta_dot);
        (mass, coriolis)
    }

    /// Every term of eq. 2.1 at (θ, θ̇), computed once for the steps that share them.
    pub fn at(&self, theta: &Vector3<f64>, theta_dot: &Vector3<f64>) -> DynamicsAt {
        self.at_posture(&Posture::new(theta), theta_dot)
    }

    /// [`Self::at`] at a [`Posture`].
    pub fn at_posture(&self, posture: &Posture, theta_dot: &Vector3<f64>) -> DynamicsAt {
        let (mass, coriolis) = self.mass_and_coriolis_at(posture, theta_dot);
        DynamicsAt::new(
            mass,
            coriolis,
            self.gravity_torque_of(&posture.links),
            self.friction_torque(theta_dot),
        )
    }

    /// g(θ) of eq. 2.1 = ∂V/∂θ: the joint torque that holds the arm still against gravity
    /// (N·m). Gravity itself exerts −g(θ).
    pub fn gravity_torque(&self, theta: &Vector3<f64>) -> Vector3<f64> {
        self.gravity_torque_of(&LinkAngles::of(theta))
    }

    /// [`Self::gravity_torque`] at a [`Posture`].
    pub fn gravity_torque_at(&self, posture: &Posture) -> Vector3<f64> {
        self.gravity_torque_of(&posture.links)
    }

    fn gravity_torque_of(&self, links: &LinkAngles) -> Vector3<f64> {
        let t = &self.terms;
        let dv_dphi = Vector3::from_fn(|k, _| {
            let SinCos { sin: s, cos: c } = links.trig[k];
            self.gravity_mps2 * (t.g_sin[k] * c - t.h_cos[k] * s)
        });
        S.transpose() * dv_dphi
    }

    /// Potential energy V(θ) = g Σ m_i z_i, zero at the height of the boom foot pin (J).
    pub fn potential_energy_j(&self, theta: &Vector3<f64>) -> f64 {
        let t = &self.terms;
        let phi = S * theta;
        (0..3)
            .map(|k| self.gravity_mps2 * (t.g_sin[k] * phi[k].sin() + t.h_cos[k] * phi[k].cos()))
            .sum()
    }

    /// Kinetic energy ½ θ̇ᵀ M θ̇ (J).
    pub fn kinetic_energy_j(&self, theta: &Vector3<f64>, theta_dot: &Vector3<f64>) -> f64 {
        0.5 * theta_dot.dot(&(self.mass_matrix(theta) * theta_dot))
    }

    /// Friction torque τ_μ = F_s tanh(θ̇/ε) + F_v θ̇, on the left of eq. 2.1: it opposes
    /// the motion (N·m).
    pub fn friction_torque(&self, theta_dot: &Vector3<f64>) -> Vector3<f64> {
        Vector3::from_fn(|i, _| {
            let f = &self.friction[i];
            f.coulomb_nm * (theta_dot[i] / self.coulomb_smoothing_rad_s).tanh()
                + f.viscous_nm_s_per_rad * theta_dot[i]
        })
    }

    /// Joint acceleration θ̈ = M⁻¹ (τ − C θ̇ − g − τ_μ) for the total applied torque
    /// τ = τ_u + τ_ext (rad/s²), by Cholesky factorisation of M.
    pub fn forward_dynamics(
        &self,
        theta: &Vector3<f64>,
        theta_dot: &Vector3<f64>,
        torque_nm: &Vector3<f64>,
    ) -> Result<Vector3<f64>, DynamicsError> {
        Self::forward_dynamics_at(&self.at(theta, theta_dot), theta_dot, torque_nm)
    }

    /// [`Self::forward_dynamics`] with the terms at (θ, θ̇) already computed.
    pub fn forward_dynamics_at(
        at: &DynamicsAt,
        theta_dot: &Vector3<f64>,
        torque_nm: &Vector3<f64>,
    ) -> Result<Vector3<f64>, DynamicsError> {
        let rhs = torque_nm - at.coriolis * theta_dot - at.gravity - at.friction;
        let factor = at.mass_factor.ok_or(DynamicsError::NotPositiveDefinite)?;
        let acc = nalgebra::Cholesky::pack_dirty(factor).solve(&rhs);
        if acc.iter().all(|v| v.is_finite()) {
            Ok(acc)
        } else {
            Err(DynamicsError::NotFinite)
        }
    }

    /// Joint torque τ = M θ̈ + C θ̇ + g + τ_μ that produces θ̈ (N·m).
    pub fn inverse_dynamics(
        &self,
        theta: &Vector3<f64>,
        theta_dot: &Vector3<f64>,
        theta_ddot: &Vector3<f64>,
    ) -> Vector3<f64> {
        self.mass_matrix(theta) * theta_ddot
            + self.coriolis_matrix(theta, theta_dot) * theta_dot
            + self.gravity_torque(theta)
            + self.friction_torque(theta_dot)
    }

    /// Centres of mass of boom, arm and bucket (with payload) in the machine frame (m),
    /// e.g. for the tipping moment about the front idler.
    pub fn link_com_positions_m(&self, theta: &Vector3<f64>) -> [Vector2<f64>; 3] {
        self.link_com_positions_of(&LinkAngles::of(theta))
    }

    /// [`Self::link_com_positions_m`] at a [`Posture`].
    pub fn link_com_positions_at(&self, posture: &Posture) -> [Vector2<f64>; 3] {
        self.link_com_positions_of(&posture.links)
    }

    fn link_com_positions_of(&self, links: &LinkAngles) -> [Vector2<f64>; 3] {
        let trig = links.trig;
        let dir = |i: usize| Vector2::new(trig[i].cos, trig[i].sin);
        let com = |i: usize| {
            let l = &self.links[i];
            l.com_along_m * dir(i) + l.com_across_m * Vector2::new(-trig[i].sin, trig[i].cos)
        };
        let arm_pin = self.boom_length_m * dir(0);
        let bucket_pin = arm_pin + self.arm_length_m * dir(1);
        [com(0), arm_pin + com(1), bucket_pin + com(2)]
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    fn reference() -> (MachineParams, ArmDynamics) {
        let p = MachineParams::embedded_default().expect("valid embedded config");
        let d = ArmDynamics::from_params(&p);
        (p, d)
    }

    #[test]
    fn the_shared_terms_are_the_separate_ones_to_the_bit() {
        let (_, d) = reference();
        let (theta, theta_dot) = (Vector3::new(0.4, -1.3, -0.7), Vector3::new(0.2, -0.3, 0.5));
        let at = d.at(&theta, &theta_dot);
        assert_eq!(at.mass, d.mass_matrix(&theta));
        assert_eq!(at.coriolis, d.coriolis_matrix(&theta, &theta_dot));
        assert_eq!(at.gravity, d.gravity_torque(&theta));
        assert_eq!(at.friction, d.friction_torque(&theta_dot));
        let torque = Vector3::new(1e5, -2e4, 3e3);
        let a = ArmDynamics::forward_dynamics_at(&at, &theta_dot, &torque).unwrap();
        let m = d.mass_matrix(&theta);
        let rhs = torque
            - d.coriolis_matrix(&theta, &theta_dot) * theta_dot
            - d.gravity_torque(&theta)
            - d.friction_torque(&theta_dot);
        assert_eq!(a, m.cholesky().unwrap().solve(&rhs));
    }

    fn frictionless(mut d: ArmDynamics) -> ArmDynamics {
        d.set_friction(
            [JointFriction {
                coulomb_nm: 0.0,
                viscous_nm_s_per_rad: 0.0,
            }; 3],
        );
        d
    }

    fn scale(m: &Matrix3<f64>) -> f64 {
        m.amax().max(1.0)
    }

    /// Ṁ along θ̇ by central differences of M(θ + h θ̇).
    fn m_dot_fd(d: &ArmDynamics, theta: &Vector3<f64>, theta_dot: &Vector3<f64>) -> Matrix3<f64> {
        let h = 1e-6;
        (d.mass_matrix(&(theta + theta_dot * h)) - d.mass_matrix(&(theta - theta_dot * h)))
            / (2.0 * h)
    }

    #[test]
    fn matches_the_two_link_textbook_model_with_a_weightless_bucket() {
        // Reference: Spong, Hutchinson & Vidyasagar, "Robot Modeling and Control" (2006),
        // planar elbow manipulator: d11, d12, d22, the Christoffel terms h = −m2 l1 lc2 sin q2,
        // and g1, g2. Bucket mass and inertia 1e-12 (negligible); no cross offsets.
        let (m1, m2, l1, lc1, lc2, i1, i2, g) =
            (3400.0, 1650.0, 6.45, 2.9, 1.2, 11000.0, 2700.0, 9.81);
        let tiny = LinkInertia {
            mass_kg: 1e-12,
            com_along_m: 0.5,
            com_across_m: 0.0,
            inertia_com_kgm2: 1e-12,
        };
        let d = ArmDynamics::new(
            l1,
            3.2,
            [
                LinkInertia {
                    mass_kg: m1,
                    com_along_m: lc1,
                    com_across_m: 0.0,
                    inertia_com_kgm2: i1,
                },
                LinkInertia {
                    mass_kg: m2,
                    com_along_m: lc2,
                    com_across_m: 0.0,
                    inertia_com_kgm2: i2,
                },
                tiny,
            ],
            [JointFriction {
                coulomb_nm: 0.0,
                viscous_nm_s_per_rad: 0.0,
            }; 3],
            0.05,
            g,
        );
        let (q1, q2) = (0.4, -1.3);
        let (qd1, qd2) = (0.7, -0.9);
        let theta = Vector3::new(q1, q2, 0.2);
        let theta_dot = Vector3::new(qd1, qd2, 0.0);
        let m = d.mass_matrix(&theta);
        let d11 = m1 * lc1 * lc1 + m2 * (l1 * l1 + lc2 * lc2 + 2.0 * l1 * lc2 * q2.cos()) + i1 + i2;
        let d12 = m2 * (lc2 * lc2 + l1 * lc2 * q2.cos()) + i2;
        let d22 = m2 * lc2 * lc2 + i2;
        let rel = |a: f64, b: f64| (a - b).abs() / b.abs().max(1.0);
        assert!(
            rel(m[(0, 0)], d11) < 1e-12
                && rel(m[(0, 1)], d12) < 1e-12
                && rel(m[(1, 1)], d22) < 1e-12
        );
        let h = -m2 * l1 * lc2 * q2.sin();
        let cv = d.coriolis_matrix(&theta, &theta_dot) * theta_dot;
        assert!(rel(cv[0], h * (2.0 * qd1 * qd2 + qd2 * qd2)) < 1e-9);
        assert!(rel(cv[1], -h * qd1 * qd1) < 1e-9);
        let gv = d.gravity_torque(&theta);
        let g2 = m2 * lc2 * g * (q1 + q2).cos();
        let g1 = (m1 * lc1 + m2 * l1) * g * q1.cos() + g2;
        assert!(rel(gv[0], g1) < 1e-9 && rel(gv[1], g2) < 1e-9);
    }

    #[test]
    fn mass_matrix_matches_link_jacobians() {
        // Independent construction: M = Σ m_i J_vᵢᵀ J_vᵢ + I_i J_ωᵢᵀ J_ωᵢ with J_v from
        // central differences of the centre-of-mass positions.
        let (p, mut d) = reference();
        d.set_payload(
            p.bucket.rated_load_kg,
            p.bucket.payload_com_along_m,
            p.bucket.payload_com_across_m,
        )
        .expect("valid payload");
        let theta = Vector3::new(0.35, -1.4, -0.5);
        let h = 1e-6;
        let mut m = Matrix3::zeros();
        for i in 0..3 {
            let mut jv = nalgebra::Matrix2x3::zeros();
            for k in 0..3 {
                let mut a = theta;
                let mut b = theta;
                a[k] += h;
                b[k] -= h;
                let col =
                    (d.link_com_positions_m(&a)[i] - d.link_com_positions_m(&b)[i]) / (2.0 * h);
                jv.set_column(k, &col);
            }
            let jw = nalgebra::RowVector3::from_fn(|_, k| if k <= i { 1.0 } else { 0.0 });
            let l = &d.links()[i];
            m += jv.transpose() * jv * l.mass_kg + jw.transpose() * jw * l.inertia_com_kgm2;
        }
        let diff = (m - d.mass_matrix(&theta)).amax();
        assert!(diff < 1e-6 * scale(&m), "diff {diff}");
    }

    #[test]
    fn gravity_torque_is_the_gradient_of_the_potential() {
        // The torque gravity exerts, −g(θ), equals −∂V/∂θ (central differences of V).
        let (_, d) = reference();
        let h = 1e-6;
        for theta in [
            Vector3::new(0.35, -1.4, -0.5),
            Vector3::new(-0.6, -2.5, 0.4),
            Vector3::new(1.0, -0.6, -2.0),
        ] {
            let g = d.gravity_torque(&theta);
            for k in 0..3 {
                let mut a = theta;
                let mut b = theta;
                a[k] += h;
                b[k] -= h;
                let dv = (d.potential_energy_j(&a) - d.potential_energy_j(&b)) / (2.0 * h);
                assert!(
                    (-g[k] - -dv).abs() <= 1e-6 * g.amax(),
                    "joint {k}: {} vs {dv}",
                    g[k]
                );
            }
        }
    }

    #[test]
    fn gravity_matches_the_com_heights() {
        // V computed from the centre-of-mass positions directly.
        let (_, d) = reference();
        let theta = Vector3::new(0.2, -1.1, -0.9);
        let com = d.link_com_positions_m(&theta);
        let v: f64 = (0..3)
            .map(|i| d.links()[i].mass_kg * d.gravity_mps2() * com[i].y)
            .sum();
        assert!((v - d.potential_energy_j(&theta)).abs() < 1e-6 * v.abs());
    }

    #[test]
    fn payload_adds_its_weight_to_the_bucket_joint() {
        // Hand reference: a point mass m at (a, c) in the bucket frame adds
        // m g (a cos φ − c sin φ) to g_bucket (its horizontal lever about the bucket pin).
        let (_, mut d) = reference();
        let theta = Vector3::new(0.35, -1.4, -0.5);
        let before = d.gravity_torque(&theta);
        let (m, a, c) = (3000.0, 0.9, 0.4);
        d.set_payload(m, a, c).expect("valid payload");
        let phi = theta.sum();
        let added = m * d.gravity_mps2() * (a * phi.cos() - c * phi.sin());
        assert!(((d.gravity_torque(&theta)[2] - before[2]) - added).abs() < 1e-6);
        assert_eq!(d.payload_kg(), 3000.0);
        d.set_payload(0.0, 0.0, 0.0).expect("empty");
        assert_eq!(d.gravity_torque(&theta), before);
        assert!(d.set_payload(-1.0, 0.0, 0.0).is_err());
        assert!(d.set_payload(f64::NAN, 0.0, 0.0).is_err());
    }

    #[test]
    fn friction_is_smoothed_coulomb_plus_viscous() {
        let (p, d) = reference();
        let eps = p.dynamics.coulomb_smoothing_rad_s;
        let f = d.friction_torque(&Vector3::new(eps, -10.0 * eps, 0.0));
        let fb = &p.joints.boom;
        // tanh(1) = 0.761594155955765.
        let expect0 =
            fb.coulomb_friction_nm * 0.761_594_155_955_765 + fb.viscous_friction_nm_s_per_rad * eps;
        assert!((f[0] - expect0).abs() < 1e-6 * expect0);
        assert!(
            f[1] < -0.99 * p.joints.arm.coulomb_friction_nm,
            "nearly full Coulomb at 10 ε"
        );
        assert_eq!(f[2], 0.0);
    }

    #[test]
    fn forward_dynamics_inverts_inverse_dynamics_and_refuses_bad_input() {
        let (_, d) = reference();
        let theta = Vector3::new(0.35, -1.4, -0.5);
        let theta_dot = Vector3::new(0.2, -0.4, 0.8);
        let acc = Vector3::new(0.5, -1.0, 2.0);
        let tau = d.inverse_dynamics(&theta, &theta_dot, &acc);
        let back = d
            .forward_dynamics(&theta, &theta_dot, &tau)
            .expect("regular");
        assert!((back - acc).amax() < 1e-9);
        // Holding torque at rest: no acceleration.
        let still = d
            .forward_dynamics(&theta, &Vector3::zeros(), &d.gravity_torque(&theta))
            .expect("regular");
        assert!(still.amax() < 1e-12);
        assert_eq!(
            d.forward_dynamics(&theta, &theta_dot, &Vector3::new(f64::NAN, 0.0, 0.0)),
            Err(DynamicsError::NotFinite)
        );
        let mut links = *d.links();
        links[2].inertia_com_kgm2 = -1e5;
        let bad = ArmDynamics::new(6.45, 3.2, links, *d.friction(), 0.05, 9.81);
        assert_eq!(
            bad.forward_dynamics(&theta, &theta_dot, &tau),
            Err(DynamicsError::NotPositiveDefinite)
        );
    }

    /// RK4 step of the dynamics with constant torque (test integrator; the plant has its own).
    fn rk4(
        d: &ArmDynamics,
        x: (Vector3<f64>, Vector3<f64>),
        tau: &Vector3<f64>,
        dt: f64,
    ) -> (Vector3<f64>, Vector3<f64>) {
        let f =
            |q: &Vector3<f64>, v: &Vector3<f64>| d.forward_dynamics(q, v, tau).expect("regular");
        let (q, v) = x;
        let a1 = f(&q, &v);
        let (q2, v2) = (q + v * (dt / 2.0), v + a1 * (dt / 2.0));
        let a2 = f(&q2, &v2);
        let (q3, v3) = (q + v2 * (dt / 2.0), v + a2 * (dt / 2.0));
        let a3 = f(&q3, &v3);
        let (q4, v4) = (q + v3 * dt, v + a3 * dt);
        let a4 = f(&q4, &v4);
        (
            q + (v + v2 * 2.0 + v3 * 2.0 + v4) * (dt / 6.0),
            v + (a1 + a2 * 2.0 + a3 * 2.0 + a4) * (dt / 6.0),
        )
    }

    #[test]
    fn unforced_frictionless_energy_drift_is_below_a_tenth_of_a_percent() {
        // 10 s at 1 kHz with RK4, falling freely (no actuator torque) from the digging
        // posture with the rated payload. Drift relative to the largest kinetic energy
        // reached (the energy actually exchanged), a stricter measure than relative to |E|.
        let (p, d) = reference();
        let mut d = frictionless(d);
        d.set_payload(
            p.bucket.rated_load_kg,
            p.bucket.payload_com_along_m,
            p.bucket.payload_com_across_m,
        )
        .expect("valid payload");
        let energy = |x: &(Vector3<f64>, Vector3<f64>)| {
            d.kinetic_energy_j(&x.0, &x.1) + d.potential_energy_j(&x.0)
        };
        let mut x = (Vector3::new(0.35, -1.4, -0.5), Vector3::new(0.3, -0.6, 1.2));
        let e0 = energy(&x);
        let mut max_kinetic = 0.0_f64;
        let mut max_drift = 0.0_f64;
        for _ in 0..10_000 {
            x = rk4(&d, x, &Vector3::zeros(), 1e-3);
            max_kinetic = max_kinetic.max(d.kinetic_energy_j(&x.0, &x.1));
            max_drift = max_drift.max((energy(&x) - e0).abs());
        }
        let rel = max_drift / max_kinetic;
        println!(
            "energy drift over 10 s: {max_drift:.3e} J of peak kinetic {max_kinetic:.3e} J ({rel:.2e})"
        );
        assert!(
            max_kinetic > 1e5,
            "the arm must actually swing ({max_kinetic} J)"
        );
        assert!(rel < 1e-3, "relative drift {rel}");
    }

    #[test]
    fn friction_only_dissipates() {
        let (_, d) = reference();
        let energy = |x: &(Vector3<f64>, Vector3<f64>)| {
            d.kinetic_energy_j(&x.0, &x.1) + d.potential_energy_j(&x.0)
        };
        let mut x = (Vector3::new(0.35, -1.4, -0.5), Vector3::new(0.3, -0.6, 1.2));
        let e_start = energy(&x);
        let mut prev = e_start;
        for _ in 0..3000 {
            x = rk4(&d, x, &Vector3::zeros(), 1e-3);
            let e = energy(&x);
            assert!(
                e <= prev + 1e-6 * e_start.abs().max(1.0),
                "energy rose: {prev} -> {e}"
            );
            prev = e;
        }
        assert!(
            prev < e_start - 1e3,
            "friction must remove energy ({e_start} -> {prev})"
        );
    }

    fn state() -> impl Strategy<Value = (Vector3<f64>, Vector3<f64>)> {
        (
            -1.0..1.2f64,
            -2.9..-0.2f64,
            -2.5..1.0f64,
            -2.0..2.0f64,
            -2.0..2.0f64,
            -3.0..3.0f64,
        )
            .prop_map(|(a, b, c, da, db, dc)| (Vector3::new(a, b, c), Vector3::new(da, db, dc)))
    }

    proptest! {
        #[test]
        fn mass_matrix_is_symmetric_positive_definite((theta, _) in state(), payload in 0.0..5000.0f64) {
            let (p, mut d) = reference();
            d.set_payload(payload, p.bucket.payload_com_along_m, p.bucket.payload_com_across_m).expect("valid");
            let m = d.mass_matrix(&theta);
            prop_assert!((m - m.transpose()).amax() <= 1e-12 * scale(&m));
            let eig = m.symmetric_eigenvalues();
            prop_assert!(eig.min() > 0.0, "eigenvalues {:?}", eig);
            prop_assert!(m.cholesky().is_some());
        }

        #[test]
        fn m_dot_minus_two_c_is_skew_symmetric((theta, theta_dot) in state()) {
            let (_, d) = reference();
            let n = m_dot_fd(&d, &theta, &theta_dot) - d.coriolis_matrix(&theta, &theta_dot) * 2.0;
            let tol = 1e-6 * scale(&d.mass_matrix(&theta)) * theta_dot.amax().max(1.0);
            prop_assert!((n + n.transpose()).amax() <= tol, "N + Nᵀ = {}", n + n.transpose());
        }

        #[test]
        fn coriolis_vector_matches_the_lagrangian((theta, theta_dot) in state()) {
            // C θ̇ = Ṁ θ̇ − ½ ∂(θ̇ᵀ M θ̇)/∂θ, both by central differences.
            let (_, d) = reference();
            let h = 1e-6;
            let grad = Vector3::from_fn(|k, _| {
                let mut a = theta;
                let mut b = theta;
                a[k] += h;
                b[k] -= h;
                (d.kinetic_energy_j(&a, &theta_dot) - d.kinetic_energy_j(&b, &theta_dot)) / (2.0 * h)
            });
            let expect = m_dot_fd(&d, &theta, &theta_dot) * theta_dot - grad;
            let got = d.coriolis_matrix(&theta, &theta_dot) * theta_dot;
            let tol = 1e-6 * scale(&d.mass_matrix(&theta)) * theta_dot.norm_squared().max(1.0);
            prop_assert!((got - expect).amax() <= tol, "{} vs {}", got, expect);
        }
    }
}
