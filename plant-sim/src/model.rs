//! The continuous-time model of the whole bench and its fixed-step RK4 integration.
//!
//! # Frames and state
//!
//! The RSM flux is integrated in the **rotor frame** (eq. 3 with `v = 0`):
//!
//! `dψ/dt = u - R_s i - ω_el J ψ`, `i = Ψ_FEM^-1(ψ)`, `m = 3/2 n_p i' J ψ` (eq. 2),
//!
//! with `ω_el = n_p ω_m`, `u = T_p(n_p θ_m)^-1 u^s` (eq. 13). The authors integrate the
//! stationary-frame flux `ψ^s = T_p(φ) ψ` instead (authors-simulation.md §3.3); both are the
//! same ODE, related by the rotation. The rotor frame is used because the current is needed
//! in that frame anyway (the FEM map is a function of the dq current, so the stator frame
//! needs two rotations per evaluation instead of one), and because a steady state is a fixed
//! point of the rotor-frame ODE, which an explicit integrator reproduces exactly: the
//! steady-state test then checks the model, not the integrator's phase error.
//!
//! The load machine (PMSM) current is integrated in its own rotor frame (angle `3 θ_m`),
//! see [`crate::pmsm`]. Shaft and DC link as in [`crate::shaft`] and [`crate::dc_link`].
//!
//! The state also carries energy meters (time integrals of the power flows, integrated by
//! the same RK4 scheme) and the period integral of the applied rotor-frame voltage.
//!
//! # Voltages
//!
//! Over one integration interval each inverter applies a constant leg vector `d` in
//! `[0, 1]^3` (the duty triple in the average model, a switch state in the switching model):
//! leg-to-negative-rail voltages `d u_dc(t)`, so `u^s = u_dc(t) Clarke(d)` and the DC-side
//! current is `i_dc = 3/2 Clarke(d) . i^s` (lossless inverter, `u_dc i_dc = 3/2 u^s . i^s`).
//! Alternatively the RSM voltage can be given directly in the rotor frame (the open-loop
//! driver's ideal source, outside the DC link).
//!
//! # Integration
//!
//! Classical RK4 with a fixed step; an interval of constant input is split into `n` equal
//! steps of at most the configured step, so switching instants are met exactly.

use nalgebra::{SVector, UnitComplex, Vector2};
use rsm_config::DcLinkConfig;
use rsm_machine::FluxModel;
use rsm_machine::flux_model::{CurrentBox, FluxInverse, InverseSettings};

use crate::angle::AngleCache;
use crate::dc_link;
use crate::pmsm::PmsmParams;
use crate::shaft::ShaftParams;

/// Number of state components.
pub(crate) const STATE_LEN: usize = 17;

/// Index of each state component.
pub(crate) mod idx {
    /// RSM rotor-frame flux d, q in Wb.
    pub const PSI_D: usize = 0;
    pub const PSI_Q: usize = 1;
    /// PMSM rotor-frame current d, q in A.
    pub const I_PMSM_D: usize = 2;
    pub const I_PMSM_Q: usize = 3;
    /// Mechanical speed in rad/s and angle (not wrapped) in rad.
    pub const OMEGA_M: usize = 4;
    pub const THETA_M: usize = 5;
    /// DC-link voltage in V.
    pub const U_DC: usize = 6;
    /// Energy meters in J.
    pub const E_SUPPLY: usize = 7;
    pub const E_RSM_DC: usize = 8;
    pub const E_RSM_COPPER: usize = 9;
    pub const W_RSM_MECH: usize = 10;
    pub const E_PMSM_DC: usize = 11;
    pub const E_PMSM_COPPER: usize = 12;
    pub const W_PMSM_MECH: usize = 13;
    pub const W_FRICTION: usize = 14;
    /// Integral of the applied RSM rotor-frame voltage d, q in V*s (reset every period).
    pub const U_D_INTEGRAL: usize = 15;
    pub const U_Q_INTEGRAL: usize = 16;
}

/// The state vector (see the module documentation and [`idx`]).
pub(crate) type State = SVector<f64, STATE_LEN>;

/// Number of leading state components the right-hand side depends on (flux, PMSM
/// current, speed, angle, DC link); the rest are quadratures (energy meters, voltage
/// integral) that nothing reads back, so RK4 needs their stage values only in the final
/// combination.
pub(crate) const DYNAMIC_LEN: usize = 7;

/// The leading [`DYNAMIC_LEN`] components of a state (what the right-hand side reads).
pub(crate) type Dynamic = SVector<f64, DYNAMIC_LEN>;

/// The dynamic part of `x`.
#[inline]
pub(crate) fn dynamic(x: &State) -> Dynamic {
    x.fixed_rows::<DYNAMIC_LEN>(0).into_owned()
}

/// The RSM's voltage source over an interval.
#[derive(Clone, Copy, Debug, PartialEq)]
pub(crate) enum RsmSource {
    /// Inverter legs: `u^s = u_dc * leg_ab_per_v` with `leg_ab_per_v = Clarke(d)`.
    Legs(Vector2<f64>),
    /// A rotor-frame voltage applied directly (no inverter, no DC-link current).
    DirectDq(Vector2<f64>),
}

/// What drives the shaft.
#[derive(Clone, Copy, Debug, PartialEq)]
pub(crate) enum ShaftDrive {
    /// Free shaft: RSM, load machine and friction torques accelerate the inertia.
    Free,
    /// Ideal speed source: the speed is held at this value (rad/s); the load machine is off.
    Held(f64),
}

/// Inputs that are constant over one integration interval.
#[derive(Clone, Copy, Debug, PartialEq)]
pub(crate) struct Drive {
    pub rsm: RsmSource,
    /// Load-machine inverter `Clarke(d)` (per volt of DC link).
    pub pmsm_leg_ab_per_v: Vector2<f64>,
    pub shaft: ShaftDrive,
}

/// Algebraic quantities at one state.
#[derive(Clone, Copy, Debug, PartialEq)]
pub(crate) struct Outputs {
    /// RSM rotor-frame current in A.
    pub i_rsm_dq_a: Vector2<f64>,
    /// RSM torque in N*m (eq. 2).
    pub torque_rsm_nm: f64,
    /// Load-machine torque in N*m.
    pub torque_pmsm_nm: f64,
    /// cos/sin of the RSM electrical angle.
    pub rsm_rotation: UnitComplex<f64>,
}

/// The bench model with its evaluation caches.
#[derive(Clone, Debug)]
pub(crate) struct Model<M> {
    pub flux_map: M,
    pub current_box: CurrentBox,
    pub inverse_settings: InverseSettings,
    pub rsm_pole_pairs: f64,
    pub rsm_resistance_ohm: f64,
    pub pmsm: PmsmParams,
    pub dc_link: DcLinkConfig,
    pub shaft: ShaftParams,
    /// Largest integration step in s.
    pub max_step_s: f64,
    /// `1 / shaft.inertia_kg_m2`.
    inverse_inertia_per_kg_m2: f64,
    rsm_angle: AngleCache,
    pmsm_angle: AngleCache,
    /// Warm start of the flux-map inverse: the last solution. (A linear predictor
    /// `i_last + L^-1 (ψ - ψ_last)` would save Newton iterations on the smooth map but puts
    /// its arithmetic on the dependency chain of every stage; the closed-form bilinear
    /// inverse only needs the cell, and the last solution's cell is almost always right.)
    i_last_a: Vector2<f64>,
    /// Inverse evaluations whose flux lay outside the map (current held at the table edge).
    pub out_of_map_count: u64,
    /// Inverse evaluations that did not converge (best iterate used).
    pub inverse_failure_count: u64,
}

/// Rotation by the angle whose cos/sin are given (nalgebra's unit complex number).
#[inline]
fn rotation(cos_sin: (f64, f64)) -> UnitComplex<f64> {
    UnitComplex::from_cos_sin_unchecked(cos_sin.0, cos_sin.1)
}

impl<M: FluxModel> Model<M> {
    /// A model; the caches start at the angle `theta_m_rad`.
    #[allow(clippy::too_many_arguments)]
    pub fn new(
        flux_map: M,
        current_box: CurrentBox,
        rsm_pole_pairs: f64,
        rsm_resistance_ohm: f64,
        pmsm: PmsmParams,
        dc_link: DcLinkConfig,
        shaft: ShaftParams,
        max_step_s: f64,
        theta_m_rad: f64,
    ) -> Self {
        Self {
            flux_map,
            current_box,
            inverse_settings: InverseSettings::default(),
            rsm_pole_pairs,
            rsm_resistance_ohm,
            rsm_angle: AngleCache::new(rsm_pole_pairs * theta_m_rad),
            pmsm_angle: AngleCache::new(pmsm.pole_pairs * theta_m_rad),
            inverse_inertia_per_kg_m2: 1.0 / shaft.inertia_kg_m2,
            pmsm,
            dc_link,
            shaft,
            max_step_s,
            i_last_a: Vector2::zeros(),
            out_of_map_count: 0,
            inverse_failure_count: 0,
        }
    }

    /// The RSM current for the flux `psi_dq_wb`: the map's inverse
    /// ([`FluxModel::inverse_with_jacobian`]: closed form per cell on the bilinear FEM map,
    /// guarded Newton otherwise), warm-started at the last solution. Outside the map the
    /// nearest boundary point is used (the authors' inverse clamps at the grid edges, §3.3).
    pub fn rsm_current_a(&mut self, psi_dq_wb: &Vector2<f64>) -> Vector2<f64> {
        let (result, _) = self.flux_map.inverse_with_jacobian(
            psi_dq_wb,
            &self.i_last_a,
            &self.current_box,
            &self.inverse_settings,
        );
        let i = match result {
            FluxInverse::Converged { i_dq_a, .. } => i_dq_a,
            FluxInverse::Unreachable { i_dq_a, .. } => {
                self.out_of_map_count += 1;
                i_dq_a
            }
            FluxInverse::NotConverged { i_dq_a, .. } => {
                self.inverse_failure_count += 1;
                i_dq_a
            }
            FluxInverse::InvalidInput => {
                self.inverse_failure_count += 1;
                Vector2::zeros()
            }
        };
        self.i_last_a = i;
        i
    }

    /// The RSM current for `psi_dq_wb` without touching the warm start or the counters
    /// (for observers: observing a run does not change it).
    pub fn rsm_current_peek_a(&self, psi_dq_wb: &Vector2<f64>) -> Vector2<f64> {
        let (result, _) = self.flux_map.inverse_with_jacobian(
            psi_dq_wb,
            &self.i_last_a,
            &self.current_box,
            &self.inverse_settings,
        );
        match result {
            FluxInverse::Converged { i_dq_a, .. }
            | FluxInverse::Unreachable { i_dq_a, .. }
            | FluxInverse::NotConverged { i_dq_a, .. } => i_dq_a,
            FluxInverse::InvalidInput => Vector2::zeros(),
        }
    }

    /// Re-bases the angle caches at `theta_m_rad` (once per period keeps the polynomial
    /// offsets small).
    pub fn rebase_angles(&mut self, theta_m_rad: f64) {
        self.rsm_angle.rebase(self.rsm_pole_pairs * theta_m_rad);
        self.pmsm_angle.rebase(self.pmsm.pole_pairs * theta_m_rad);
    }

    /// Current, torques and the RSM rotation at state `x`.
    pub fn outputs(&mut self, x: &Dynamic) -> Outputs {
        let psi = Vector2::new(x[idx::PSI_D], x[idx::PSI_Q]);
        let i = self.rsm_current_a(&psi);
        let i_pmsm = Vector2::new(x[idx::I_PMSM_D], x[idx::I_PMSM_Q]);
        Outputs {
            i_rsm_dq_a: i,
            torque_rsm_nm: rsm_machine::torque_nm(self.rsm_pole_pairs, &i, &psi),
            torque_pmsm_nm: self.pmsm.torque_nm(&i_pmsm),
            rsm_rotation: rotation(
                self.rsm_angle
                    .cos_sin_in_step(self.rsm_pole_pairs * x[idx::THETA_M]),
            ),
        }
    }

    /// As [`Model::outputs`] without touching any cache (the inverse's warm start, the angle
    /// cache): reading the state never changes the simulation.
    pub fn outputs_peek(&self, x: &Dynamic) -> Outputs {
        let psi = Vector2::new(x[idx::PSI_D], x[idx::PSI_Q]);
        let i = self.rsm_current_peek_a(&psi);
        let i_pmsm = Vector2::new(x[idx::I_PMSM_D], x[idx::I_PMSM_Q]);
        let (sin, cos) = (self.rsm_pole_pairs * x[idx::THETA_M]).sin_cos();
        Outputs {
            i_rsm_dq_a: i,
            torque_rsm_nm: rsm_machine::torque_nm(self.rsm_pole_pairs, &i, &psi),
            torque_pmsm_nm: self.pmsm.torque_nm(&i_pmsm),
            rsm_rotation: rotation((cos, sin)),
        }
    }

    /// `dx/dt` at the state with dynamic part `x` under `drive` (the quadratures do not
    /// enter the right-hand side).
    pub fn derivative(&mut self, x: &Dynamic, drive: &Drive) -> State {
        let theta = x[idx::THETA_M];
        let held = matches!(drive.shaft, ShaftDrive::Held(_));
        let omega = match drive.shaft {
            ShaftDrive::Held(omega) => omega,
            ShaftDrive::Free => x[idx::OMEGA_M],
        };
        let u_dc = x[idx::U_DC];
        let out = self.outputs(x);
        let psi = Vector2::new(x[idx::PSI_D], x[idx::PSI_Q]);
        let i = out.i_rsm_dq_a;

        // RSM (eq. 3 with v = 0, voltage by eq. 13).
        let (u_dq, i_dc_rsm) = match drive.rsm {
            RsmSource::Legs(leg_ab) => {
                let leg_dq = out.rsm_rotation.inverse_transform_vector(&leg_ab);
                (leg_dq * u_dc, 1.5 * leg_dq.dot(&i))
            }
            RsmSource::DirectDq(u_dq) => (u_dq, 0.0),
        };
        let omega_el = self.rsm_pole_pairs * omega;
        let j_psi = Vector2::new(-psi.y, psi.x);
        let dpsi = u_dq - self.rsm_resistance_ohm * i - omega_el * j_psi;

        // Load machine (off with the ideal speed source).
        let i_pmsm = Vector2::new(x[idx::I_PMSM_D], x[idx::I_PMSM_Q]);
        let (di_pmsm, i_dc_pmsm) = if held {
            (Vector2::zeros(), 0.0)
        } else {
            let rot = rotation(
                self.pmsm_angle
                    .cos_sin_in_step(self.pmsm.pole_pairs * theta),
            );
            let leg_dq = rot.inverse_transform_vector(&drive.pmsm_leg_ab_per_v);
            let u = leg_dq * u_dc;
            let di = self
                .pmsm
                .current_derivative_a_s(&i_pmsm, &u, self.pmsm.pole_pairs * omega);
            (di, 1.5 * leg_dq.dot(&i_pmsm))
        };
        let torque_pmsm = if held { 0.0 } else { out.torque_pmsm_nm };

        // Shaft.
        let torque_friction = self.shaft.friction_torque_nm(omega);
        let domega = if held {
            0.0
        } else {
            (out.torque_rsm_nm + torque_pmsm + torque_friction) * self.inverse_inertia_per_kg_m2
        };

        // DC link.
        let i_load = i_dc_rsm + i_dc_pmsm;
        let (du_dc, p_supply) =
            dc_link::voltage_derivative_and_supply_power(&self.dc_link, u_dc, i_load);

        let mut dx = State::zeros();
        dx[idx::PSI_D] = dpsi.x;
        dx[idx::PSI_Q] = dpsi.y;
        dx[idx::I_PMSM_D] = di_pmsm.x;
        dx[idx::I_PMSM_Q] = di_pmsm.y;
        dx[idx::OMEGA_M] = domega;
        dx[idx::THETA_M] = omega;
        dx[idx::U_DC] = du_dc;
        dx[idx::E_SUPPLY] = p_supply;
        dx[idx::E_RSM_DC] = u_dc * i_dc_rsm;
        dx[idx::E_RSM_COPPER] = 1.5 * self.rsm_resistance_ohm * i.norm_squared();
        dx[idx::W_RSM_MECH] = out.torque_rsm_nm * omega;
        dx[idx::E_PMSM_DC] = u_dc * i_dc_pmsm;
        dx[idx::E_PMSM_COPPER] = if held {
            0.0
        } else {
            1.5 * self.pmsm.stator_resistance_ohm * i_pmsm.norm_squared()
        };
        dx[idx::W_PMSM_MECH] = torque_pmsm * omega;
        dx[idx::W_FRICTION] = torque_friction * omega;
        dx[idx::U_D_INTEGRAL] = u_dq.x;
        dx[idx::U_Q_INTEGRAL] = u_dq.y;
        dx
    }

    /// One classical RK4 step of length `h`. The stage states are formed for the dynamic
    /// components only (the quadratures' stage values are never read); every component's
    /// result is the full RK4 combination. The stages' rotations rotate the step's start
    /// angle ([`AngleCache::begin_step`]).
    pub fn rk4_step(&mut self, x: &State, h: f64, drive: &Drive) -> State {
        let theta = x[idx::THETA_M];
        self.rsm_angle.begin_step(self.rsm_pole_pairs * theta);
        self.pmsm_angle.begin_step(self.pmsm.pole_pairs * theta);
        let x_dyn = dynamic(x);
        let k1 = self.derivative(&x_dyn, drive);
        let k2 = self.derivative(&(x_dyn + dynamic(&k1) * (0.5 * h)), drive);
        let k3 = self.derivative(&(x_dyn + dynamic(&k2) * (0.5 * h)), drive);
        let k4 = self.derivative(&(x_dyn + dynamic(&k3) * h), drive);
        x + (k1 + (k2 + k3) * 2.0 + k4) * (h / 6.0)
    }

    /// Integrates `duration_s` under a constant `drive` in equal steps of at most
    /// `max_step_s`, calling `observer(self, t_offset_s, &x)` after every step.
    pub fn advance<F: FnMut(&Self, f64, &State)>(
        &mut self,
        x: &mut State,
        duration_s: f64,
        drive: &Drive,
        observer: &mut F,
    ) {
        if duration_s.is_nan() || duration_s <= 0.0 {
            return;
        }
        if let ShaftDrive::Held(omega) = drive.shaft {
            x[idx::OMEGA_M] = omega;
        }
        // Number of steps: ceil(duration/h), robust to rounding of an exact multiple.
        let ratio = duration_s / self.max_step_s;
        let steps = (ratio * (1.0 - 1e-12)).ceil().max(1.0) as u64;
        let h = duration_s / steps as f64;
        for n in 1..=steps {
            *x = self.rk4_step(x, h, drive);
            observer(self, h * n as f64, x);
        }
    }
}
