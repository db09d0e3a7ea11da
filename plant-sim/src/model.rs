//! The continuous-time model of the whole bench and its fixed-step Runge-Kutta integration.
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
//! The state also carries the period integral of the applied rotor-frame voltage. With
//! `plant.energy_meters` on, energy meters (time integrals of the power flows) are
//! integrated by the same Runge-Kutta scheme beside it ([`Meters`]); nothing reads them
//! back, so they change no other state bit, and off they cost nothing.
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
//! An explicit Runge-Kutta method with a fixed step (`plant.integrator`, [`Integrator`]),
//! one step routine driven by the method's Butcher tableau ([`Tableau`]): Dormand-Prince
//! 5(4), fifth order with six stages (the default, at one step per 250 us period: the
//! cheapest choice within 1 mA and 0.01 N*m of RK4 at 1 us over paper-157, issue 12),
//! Bogacki-Shampine, third order with three stages (Simulink's fixed-step `ode3`, the
//! authors' solver at 10 us; stages at `0, h/2, 3h/4`, weights `2/9, 3/9, 4/9`; bit for bit
//! the former hand-written step), or classical RK4 (fourth order, four stages, the fine
//! reference of the accuracy tests). An interval of constant input is split into `n` equal
//! steps of at most the configured step, so switching instants are met exactly. The stages
//! rotate the inverters' vectors from the step's start angle
//! ([`AngleCache::rotor_frame_in_step`]), form only the dynamic part of the stage state and
//! leave the quadratures to the final combination.

use nalgebra::{SVector, UnitComplex, Vector2};
use rsm_config::{DcLinkConfig, Integrator};
use rsm_machine::FluxModel;
use rsm_machine::flux_model::{CurrentBox, FluxInverse, InverseSettings};

use crate::angle::AngleCache;
use crate::dc_link;
use crate::pmsm::PmsmParams;
use crate::shaft::ShaftParams;

/// Number of state components.
pub(crate) const STATE_LEN: usize = 9;

/// Index of each state component (read and written through [`StateView`] and
/// [`VoltageIntegral`] only).
mod idx {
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
    /// Integral of the applied RSM rotor-frame voltage d, q in V*s (reset every period).
    pub const U_D_INTEGRAL: usize = 7;
    pub const U_Q_INTEGRAL: usize = 8;
}

/// Index of each energy meter in [`Meters`] (J).
pub(crate) mod meter {
    /// Delivered by the supply into the DC link.
    pub const SUPPLY: usize = 0;
    /// Drawn by the RSM inverter, RSM copper losses, RSM mechanical work.
    pub const RSM_DC: usize = 1;
    pub const RSM_COPPER: usize = 2;
    pub const RSM_MECHANICAL: usize = 3;
    /// Drawn by the load-machine inverter, its copper losses, its mechanical work.
    pub const PMSM_DC: usize = 4;
    pub const PMSM_COPPER: usize = 5;
    pub const PMSM_MECHANICAL: usize = 6;
    /// Work of the friction torque.
    pub const FRICTION: usize = 7;
}

/// The energy meters, time integrals of the power flows in J (see [`meter`]).
pub(crate) type Meters = SVector<f64, 8>;

/// The state vector (see the module documentation and [`idx`]).
pub(crate) type State = SVector<f64, STATE_LEN>;

/// Number of leading state components the right-hand side depends on (flux, PMSM
/// current, speed, angle, DC link); the rest is a quadrature (the voltage integral) that
/// nothing reads back, so the integrator needs its stage values only in the final
/// combination.
pub(crate) const DYNAMIC_LEN: usize = 7;

/// The leading [`DYNAMIC_LEN`] components of a state (what the right-hand side reads).
pub(crate) type Dynamic = SVector<f64, DYNAMIC_LEN>;

/// The dynamic part of `x`.
#[inline]
pub(crate) fn dynamic(x: &State) -> Dynamic {
    x.fixed_rows::<DYNAMIC_LEN>(0).into_owned()
}

/// The state at rest electrically (zero flux, zero load-machine current, zero voltage
/// integral) at the speed `omega_m_rad_s`, the angle `theta_m_rad` and the DC-link voltage
/// `u_dc_v`.
pub(crate) fn initial_state(omega_m_rad_s: f64, theta_m_rad: f64, u_dc_v: f64) -> State {
    let mut x = State::zeros();
    x[idx::OMEGA_M] = omega_m_rad_s;
    x[idx::THETA_M] = theta_m_rad;
    x[idx::U_DC] = u_dc_v;
    x
}

/// The components of a state or of its dynamic part by name (see [`idx`] for the layout).
pub(crate) trait StateView {
    /// RSM rotor-frame flux in Wb.
    fn psi_dq_wb(&self) -> Vector2<f64>;
    /// Sets the RSM rotor-frame flux in Wb.
    fn set_psi_dq_wb(&mut self, psi_dq_wb: &Vector2<f64>);
    /// Load-machine rotor-frame current in A.
    fn i_pmsm_dq_a(&self) -> Vector2<f64>;
    /// Mechanical speed in rad/s.
    fn omega_m_rad_s(&self) -> f64;
    /// Sets the mechanical speed in rad/s.
    fn set_omega_m_rad_s(&mut self, omega_m_rad_s: f64);
    /// Mechanical angle (not wrapped) in rad.
    fn theta_m_rad(&self) -> f64;
    /// DC-link voltage in V.
    fn u_dc_v(&self) -> f64;
}

/// [`StateView`] for vector types holding at least the dynamic components.
macro_rules! impl_state_view {
    ($($t:ty),*) => {$(
        impl StateView for $t {
            #[inline(always)]
            fn psi_dq_wb(&self) -> Vector2<f64> {
                Vector2::new(self[idx::PSI_D], self[idx::PSI_Q])
            }
            #[inline(always)]
            fn set_psi_dq_wb(&mut self, psi_dq_wb: &Vector2<f64>) {
                self[idx::PSI_D] = psi_dq_wb.x;
                self[idx::PSI_Q] = psi_dq_wb.y;
            }
            #[inline(always)]
            fn i_pmsm_dq_a(&self) -> Vector2<f64> {
                Vector2::new(self[idx::I_PMSM_D], self[idx::I_PMSM_Q])
            }
            #[inline(always)]
            fn omega_m_rad_s(&self) -> f64 {
                self[idx::OMEGA_M]
            }
            #[inline(always)]
            fn set_omega_m_rad_s(&mut self, omega_m_rad_s: f64) {
                self[idx::OMEGA_M] = omega_m_rad_s;
            }
            #[inline(always)]
            fn theta_m_rad(&self) -> f64 {
                self[idx::THETA_M]
            }
            #[inline(always)]
            fn u_dc_v(&self) -> f64 {
                self[idx::U_DC]
            }
        }
    )*};
}

impl_state_view!(State, Dynamic);

/// The period integral of the applied RSM rotor-frame voltage (a quadrature of the full
/// state only).
pub(crate) trait VoltageIntegral {
    /// The integral since the last reset in V*s.
    fn u_integral_dq_v_s(&self) -> Vector2<f64>;
    /// Resets the integral to zero.
    fn reset_u_integral(&mut self);
}

impl VoltageIntegral for State {
    #[inline]
    fn u_integral_dq_v_s(&self) -> Vector2<f64> {
        Vector2::new(self[idx::U_D_INTEGRAL], self[idx::U_Q_INTEGRAL])
    }

    #[inline]
    fn reset_u_integral(&mut self) {
        self[idx::U_D_INTEGRAL] = 0.0;
        self[idx::U_Q_INTEGRAL] = 0.0;
    }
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

/// The right-hand side at one stage, with what the next stage state and the energy meters
/// need.
#[derive(Clone, Copy, Debug)]
struct Rates {
    /// `dx/dt`.
    dx: State,
    /// The RSM current of the stage in A.
    i_rsm_dq_a: Vector2<f64>,
    /// `dψ/dt + R_s i = u - ω_el J ψ` in V.
    dpsi_without_r: Vector2<f64>,
    /// The other stage quantities the power flows are formed of ([`Model::power_w`], only
    /// with the energy meters on).
    power: StagePower,
}

impl Rates {
    /// All zero (the initial value of a step's stage array).
    const ZERO: Self = Self {
        dx: State::from_array_storage(nalgebra::ArrayStorage([[0.0; STATE_LEN]])),
        i_rsm_dq_a: Vector2::new(0.0, 0.0),
        dpsi_without_r: Vector2::new(0.0, 0.0),
        power: StagePower {
            u_dc_v: 0.0,
            omega_m_rad_s: 0.0,
            i_dc_rsm_a: 0.0,
            i_dc_pmsm_a: 0.0,
            i_pmsm_dq_a: Vector2::new(0.0, 0.0),
            torque_rsm_nm: 0.0,
            torque_pmsm_nm: 0.0,
            torque_friction_nm: 0.0,
        },
    };
}

/// The quantities of one stage the power flows are formed of, besides the RSM current
/// ([`Rates::i_rsm_dq_a`]).
#[derive(Clone, Copy, Debug)]
struct StagePower {
    u_dc_v: f64,
    omega_m_rad_s: f64,
    /// DC-side currents of both inverters in A.
    i_dc_rsm_a: f64,
    i_dc_pmsm_a: f64,
    /// The load machine's rotor-frame current in A (zero while it is off).
    i_pmsm_dq_a: Vector2<f64>,
    torque_rsm_nm: f64,
    torque_pmsm_nm: f64,
    torque_friction_nm: f64,
}

/// An explicit Runge-Kutta method of `S` stages by its Butcher tableau. The right-hand
/// side is autonomous over an integration interval (the inputs are constant, time enters
/// only through the state's angle), so the nodes `c` are not used by the step; they are
/// kept to check the tableau (`c_i = sum_j a_ij`).
#[derive(Clone, Copy, Debug, PartialEq)]
pub(crate) struct Tableau<const S: usize> {
    /// `a[i][j]`, zero for `j >= i` (explicit).
    pub a: [[f64; S]; S],
    /// Weights, as numerators over `b_divisor` (the step is `x + (sum b_i k_i) (h /
    /// b_divisor)`: small integers keep the authors' `ode3` combination exact).
    pub b: [f64; S],
    pub b_divisor: f64,
    /// Nodes `c_i`.
    pub c: [f64; S],
}

/// Bogacki-Shampine, third order, three stages (Simulink's fixed-step `ode3`, the
/// authors' solver; its embedded second-order fourth stage is not used with a fixed step):
/// stages at `0, h/2, 3h/4`, weights `2/9, 3/9, 4/9`.
pub(crate) static BOGACKI_SHAMPINE: Tableau<3> = Tableau {
    a: [[0.0, 0.0, 0.0], [0.5, 0.0, 0.0], [0.0, 0.75, 0.0]],
    b: [2.0, 3.0, 4.0],
    b_divisor: 9.0,
    c: [0.0, 0.5, 0.75],
};

/// Classical Runge-Kutta, fourth order, four stages: `x + h (k1 + 2 k2 + 2 k3 + k4) / 6`.
pub(crate) static RK4: Tableau<4> = Tableau {
    a: [
        [0.0, 0.0, 0.0, 0.0],
        [0.5, 0.0, 0.0, 0.0],
        [0.0, 0.5, 0.0, 0.0],
        [0.0, 0.0, 1.0, 0.0],
    ],
    b: [1.0, 2.0, 2.0, 1.0],
    b_divisor: 6.0,
    c: [0.0, 0.5, 0.5, 1.0],
};

/// Dormand-Prince 5(4), the fifth-order solution with a fixed step (Simulink's `ode5`):
/// six stages (the seventh stage of the pair only serves the error estimate; its weight in
/// the fifth-order solution is zero).
pub(crate) static DORMAND_PRINCE5: Tableau<6> = Tableau {
    a: [
        [0.0, 0.0, 0.0, 0.0, 0.0, 0.0],
        [1.0 / 5.0, 0.0, 0.0, 0.0, 0.0, 0.0],
        [3.0 / 40.0, 9.0 / 40.0, 0.0, 0.0, 0.0, 0.0],
        [44.0 / 45.0, -56.0 / 15.0, 32.0 / 9.0, 0.0, 0.0, 0.0],
        [
            19372.0 / 6561.0,
            -25360.0 / 2187.0,
            64448.0 / 6561.0,
            -212.0 / 729.0,
            0.0,
            0.0,
        ],
        [
            9017.0 / 3168.0,
            -355.0 / 33.0,
            46732.0 / 5247.0,
            49.0 / 176.0,
            -5103.0 / 18656.0,
            0.0,
        ],
    ],
    b: [
        35.0 / 384.0,
        0.0,
        500.0 / 1113.0,
        125.0 / 192.0,
        -2187.0 / 6784.0,
        11.0 / 84.0,
    ],
    b_divisor: 1.0,
    c: [0.0, 1.0 / 5.0, 3.0 / 10.0, 4.0 / 5.0, 8.0 / 9.0, 1.0],
};

/// What the stages of one integration step share: the inverters' vectors (per volt of DC
/// link) in the rotor frames at the step's start angle.
#[derive(Clone, Copy, Debug)]
struct StepFrame {
    rsm_leg_dq_per_v: Vector2<f64>,
    pmsm_leg_dq_per_v: Vector2<f64>,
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
    /// The Runge-Kutta method of each step.
    pub integrator: Integrator,
    /// The energy meters since the start, when they are integrated (`plant.energy_meters`).
    pub meters: Option<Meters>,
    /// `1 / shaft.inertia_kg_m2`.
    inverse_inertia_per_kg_m2: f64,
    /// `1 / pmsm.stator_inductance_h`.
    pmsm_inverse_inductance_per_h: f64,
    rsm_angle: AngleCache,
    pmsm_angle: AngleCache,
    /// Warm start of the flux-map inverse: the current of the last first stage of a step
    /// (the previous step's for a first stage, the step's own for the later stages). The
    /// closed-form bilinear inverse only needs its cell, which is almost always the
    /// solution's; a guess from the first stage keeps the cell search of the first and
    /// last stages off the dependency chain from one stage's current to the next stage's
    /// flux (the last stage's solution would put it there, a linear predictor too), and is
    /// fresh enough where the switching model's ripple crosses grid lines.
    i_guess_a: Vector2<f64>,
    /// Inverse evaluations whose flux lay outside the map (current held at the table edge).
    pub out_of_map_count: u64,
    /// Inverse evaluations that did not converge (best iterate used).
    pub inverse_failure_count: u64,
}

/// `sum_i b_i f(k_i)` over the nonzero weights, from the first on (with a constant tableau
/// the loop unrolls to the nonzero terms; `psi -= 0` style zero terms are never formed).
#[inline(always)]
fn weighted_sum<const S: usize, const N: usize>(
    k: &[Rates; S],
    b: &[f64; S],
    f: impl Fn(&Rates) -> SVector<f64, N>,
) -> SVector<f64, N> {
    let mut sum = SVector::<f64, N>::zeros();
    let mut first = true;
    for (kj, &bj) in k.iter().zip(b) {
        if bj == 0.0 {
            continue;
        }
        let term = f(kj) * bj;
        if first {
            sum = term;
            first = false;
        } else {
            sum += term;
        }
    }
    sum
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
        integrator: Integrator,
        energy_meters: bool,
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
            pmsm_inverse_inductance_per_h: 1.0 / pmsm.stator_inductance_h,
            pmsm,
            dc_link,
            shaft,
            max_step_s,
            integrator,
            meters: energy_meters.then(Meters::zeros),
            i_guess_a: Vector2::zeros(),
            out_of_map_count: 0,
            inverse_failure_count: 0,
        }
    }

    /// The RSM current for the flux `psi_dq_wb`: the map's inverse ([`FluxModel::inverse`]:
    /// closed form per cell on the bilinear FEM map, guarded Newton otherwise),
    /// warm-started at the current of the last first stage of a step. Outside the map the
    /// nearest boundary point is used (the authors' inverse clamps at the grid edges,
    /// §3.3); such evaluations and failed ones are counted.
    #[inline(always)]
    pub fn rsm_current_a(&mut self, psi_dq_wb: &Vector2<f64>) -> Vector2<f64> {
        match self.flux_map.inverse(
            psi_dq_wb,
            &self.i_guess_a,
            &self.current_box,
            &self.inverse_settings,
        ) {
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
        }
    }

    /// The RSM current for `psi_dq_wb` without touching the warm start or the counters
    /// (for observers: observing a run does not change it).
    pub fn rsm_current_peek_a(&self, psi_dq_wb: &Vector2<f64>) -> Vector2<f64> {
        match self.flux_map.inverse(
            psi_dq_wb,
            &self.i_guess_a,
            &self.current_box,
            &self.inverse_settings,
        ) {
            FluxInverse::Converged { i_dq_a, .. }
            | FluxInverse::Unreachable { i_dq_a, .. }
            | FluxInverse::NotConverged { i_dq_a, .. } => i_dq_a,
            FluxInverse::InvalidInput => Vector2::zeros(),
        }
    }

    /// Re-bases the angle caches at `theta_m_rad` (once per period keeps the polynomial
    /// offsets small and resets the step chain's rounding).
    pub fn rebase_angles(&mut self, theta_m_rad: f64) {
        self.rsm_angle.rebase(self.rsm_pole_pairs * theta_m_rad);
        self.pmsm_angle.rebase(self.pmsm.pole_pairs * theta_m_rad);
    }

    /// Current, torques and the RSM rotation at state `x`, without touching any cache (the
    /// inverse's warm start, the angle cache): reading the state never changes the
    /// simulation. The rotation is `sin_cos` of the angle (the cache's base values at
    /// the base angle, the same bits).
    pub fn outputs_peek(&self, x: &Dynamic) -> Outputs {
        let psi = x.psi_dq_wb();
        let i = self.rsm_current_peek_a(&psi);
        let i_pmsm = x.i_pmsm_dq_a();
        Outputs {
            i_rsm_dq_a: i,
            torque_rsm_nm: rsm_machine::torque_nm(self.rsm_pole_pairs, &i, &psi),
            torque_pmsm_nm: self.pmsm.torque_nm(&i_pmsm),
            rsm_rotation: rotation(
                self.rsm_angle
                    .cos_sin_exact(self.rsm_pole_pairs * x.theta_m_rad()),
            ),
        }
    }

    /// `dx/dt` at the state with dynamic part `x` under `drive` (the quadratures do not
    /// enter the right-hand side), with the inverters' vectors of the step's `frame`.
    #[inline(always)]
    fn derivative(&mut self, x: &Dynamic, drive: &Drive, frame: &StepFrame) -> Rates {
        let theta = x.theta_m_rad();
        let (omega, free) = match drive.shaft {
            ShaftDrive::Held(omega) => (omega, false),
            ShaftDrive::Free => (x.omega_m_rad_s(), true),
        };
        let u_dc = x.u_dc_v();
        let psi = x.psi_dq_wb();
        let i = self.rsm_current_a(&psi);

        // RSM (eq. 3 with v = 0, voltage by eq. 13, torque by eq. 2).
        let (u_dq, i_dc_rsm) = match drive.rsm {
            RsmSource::Legs(leg_ab) => {
                let leg_dq = self.rsm_angle.rotor_frame_in_step(
                    self.rsm_pole_pairs * theta,
                    &leg_ab,
                    &frame.rsm_leg_dq_per_v,
                );
                (leg_dq * u_dc, 1.5 * leg_dq.dot(&i))
            }
            RsmSource::DirectDq(u_dq) => (u_dq, 0.0),
        };
        let omega_el = self.rsm_pole_pairs * omega;
        let j_psi = Vector2::new(-psi.y, psi.x);
        let dpsi_without_r = u_dq - omega_el * j_psi;
        let dpsi = dpsi_without_r - self.rsm_resistance_ohm * i;
        let torque_rsm = rsm_machine::torque_nm(self.rsm_pole_pairs, &i, &psi);

        // Load machine (off with the ideal speed source).
        let i_pmsm = x.i_pmsm_dq_a();
        let (di_pmsm, i_dc_pmsm, torque_pmsm, i_pmsm_on) = if free {
            let leg_dq = self.pmsm_angle.rotor_frame_in_step(
                self.pmsm.pole_pairs * theta,
                &drive.pmsm_leg_ab_per_v,
                &frame.pmsm_leg_dq_per_v,
            );
            let di = self.pmsm.current_derivative_a_s(
                &i_pmsm,
                &(leg_dq * u_dc),
                self.pmsm.pole_pairs * omega,
                self.pmsm_inverse_inductance_per_h,
            );
            (
                di,
                1.5 * leg_dq.dot(&i_pmsm),
                self.pmsm.torque_nm(&i_pmsm),
                i_pmsm,
            )
        } else {
            (Vector2::zeros(), 0.0, 0.0, Vector2::zeros())
        };

        // Shaft.
        let torque_friction = self.shaft.friction_torque_nm(omega);
        let domega = if free {
            (torque_rsm + torque_pmsm + torque_friction) * self.inverse_inertia_per_kg_m2
        } else {
            0.0
        };

        // DC link.
        let du_dc = dc_link::voltage_derivative_v_s(&self.dc_link, u_dc, i_dc_rsm + i_dc_pmsm);

        Rates {
            // In the order of `idx`.
            dx: State::from([
                dpsi.x, dpsi.y, di_pmsm.x, di_pmsm.y, domega, omega, du_dc, u_dq.x, u_dq.y,
            ]),
            i_rsm_dq_a: i,
            dpsi_without_r,
            power: StagePower {
                u_dc_v: u_dc,
                omega_m_rad_s: omega,
                i_dc_rsm_a: i_dc_rsm,
                i_dc_pmsm_a: i_dc_pmsm,
                i_pmsm_dq_a: i_pmsm_on,
                torque_rsm_nm: torque_rsm,
                torque_pmsm_nm: torque_pmsm,
                torque_friction_nm: torque_friction,
            },
        }
    }

    /// The power flows of one stage in W, the rates of the energy meters (in the order of
    /// [`meter`]).
    #[inline(always)]
    fn power_w(&self, k: &Rates) -> Meters {
        let p = &k.power;
        let (u_dc, omega) = (p.u_dc_v, p.omega_m_rad_s);
        Meters::from([
            dc_link::supply_power_w(&self.dc_link, u_dc, p.i_dc_rsm_a + p.i_dc_pmsm_a),
            u_dc * p.i_dc_rsm_a,
            1.5 * self.rsm_resistance_ohm * k.i_rsm_dq_a.norm_squared(),
            p.torque_rsm_nm * omega,
            u_dc * p.i_dc_pmsm_a,
            1.5 * self.pmsm.stator_resistance_ohm * p.i_pmsm_dq_a.norm_squared(),
            p.torque_pmsm_nm * omega,
            p.torque_friction_nm * omega,
        ])
    }

    /// Starts a step at state `x`: the step's start angles ([`AngleCache::begin_step`], only
    /// for the machines whose inverter is modelled) and the inverters' vectors there.
    #[inline(always)]
    fn begin_step(&mut self, x: &State, drive: &Drive) -> StepFrame {
        let theta = x.theta_m_rad();
        let rsm_leg_dq_per_v = match drive.rsm {
            RsmSource::Legs(leg_ab) => {
                self.rsm_angle.begin_step(self.rsm_pole_pairs * theta);
                self.rsm_angle.rotor_frame_at_step(&leg_ab)
            }
            RsmSource::DirectDq(_) => Vector2::zeros(),
        };
        let pmsm_leg_dq_per_v = match drive.shaft {
            ShaftDrive::Free => {
                self.pmsm_angle.begin_step(self.pmsm.pole_pairs * theta);
                self.pmsm_angle
                    .rotor_frame_at_step(&drive.pmsm_leg_ab_per_v)
            }
            ShaftDrive::Held(_) => Vector2::zeros(),
        };
        StepFrame {
            rsm_leg_dq_per_v,
            pmsm_leg_dq_per_v,
        }
    }

    /// The first stage of a step, at its start `x0`; its current is the warm start of the
    /// step's later stages and of the next step's first.
    #[inline(always)]
    fn first_stage(&mut self, x0: &Dynamic, drive: &Drive, frame: &StepFrame) -> Rates {
        let k1 = self.derivative(x0, drive, frame);
        self.i_guess_a = k1.i_rsm_dq_a;
        k1
    }

    /// The dynamic part of the stage state `x0 + h sum_{j<stage} a_j k_j` of the stage whose
    /// tableau row is `row` (zero entries are skipped: with a constant tableau the loop
    /// unrolls to the nonzero terms). The flux is formed as
    /// `(ψ0 + sum_j (a_j h) w_j) - sum_j (a_j h R_s) i_j` with `w = dψ/dt + R_s i`
    /// ([`Rates::dpsi_without_r`]): the same stage value (to rounding), with one product
    /// and one difference between the previous stage's current and this stage's flux (for
    /// a row with one entry), the dependency chain through the stages.
    #[inline(always)]
    fn stage_state_of_row<const S: usize>(
        &self,
        x0: &Dynamic,
        k: &[Rates; S],
        row: &[f64; S],
        stage: usize,
        h: f64,
    ) -> Dynamic {
        let mut x = *x0;
        let mut psi = x0.psi_dq_wb();
        let mut resistive = Vector2::zeros();
        let mut first = true;
        for (&a, kj) in row.iter().zip(k).take(stage) {
            if a == 0.0 {
                continue;
            }
            let ah = a * h;
            x += dynamic(&kj.dx) * ah;
            psi += kj.dpsi_without_r * ah;
            let r = kj.i_rsm_dq_a * (ah * self.rsm_resistance_ohm);
            if first {
                resistive = r;
                first = false;
            } else {
                resistive += r;
            }
        }
        psi -= resistive;
        x.set_psi_dq_wb(&psi);
        x
    }

    /// One step of length `h` of the explicit Runge-Kutta method `tableau`: stage `i` at
    /// `x0 + h sum_{j<i} a_ij k_j`, `x + (sum_i b_i k_i) (h / b_divisor)` (zero weights
    /// skipped, the sum from the first stage on). Stage states are formed for the dynamic
    /// components only (the quadratures' stage values are never read). With `METERS` the
    /// energy meters advance by the same weights.
    #[inline(always)]
    fn rk_step<const S: usize, const METERS: bool>(
        &mut self,
        x: &mut State,
        h: f64,
        drive: &Drive,
        tableau: &'static Tableau<S>,
    ) {
        let frame = self.begin_step(x, drive);
        let x0 = dynamic(x);
        let mut k = [Rates::ZERO; S];
        k[0] = self.first_stage(&x0, drive, &frame);
        for stage in 1..S {
            let xs = self.stage_state_of_row(&x0, &k, &tableau.a[stage], stage, h);
            k[stage] = self.derivative(&xs, drive, &frame);
        }
        let scale = h / tableau.b_divisor;
        *x += weighted_sum(&k, &tableau.b, |kj| kj.dx) * scale;
        if METERS {
            let increment = weighted_sum(&k, &tableau.b, |kj| self.power_w(kj)) * scale;
            if let Some(meters) = self.meters.as_mut() {
                *meters += increment;
            }
        }
    }

    /// Integrates `duration_s` under a constant `drive` in equal steps of at most
    /// `max_step_s` with the configured integrator, calling `observer(self, t_offset_s, &x)`
    /// after every step.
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
            x.set_omega_m_rad_s(omega);
        }
        // Number of steps: ceil(duration/h), robust to rounding of an exact multiple.
        let ratio = duration_s / self.max_step_s;
        let steps = (ratio * (1.0 - 1e-12)).ceil().max(1.0) as u64;
        let h = duration_s / steps as f64;
        // One loop per method and metering (a compile-time choice: without the meters
        // the stages' power flows are never formed).
        let mut repeat = |model: &mut Self, step: fn(&mut Self, &mut State, f64, &Drive)| {
            for n in 1..=steps {
                step(model, x, h, drive);
                observer(model, h * n as f64, x);
            }
        };
        match (self.integrator, self.meters.is_some()) {
            (Integrator::BogackiShampine, false) => repeat(self, |m, x, h, d| {
                m.rk_step::<3, false>(x, h, d, &BOGACKI_SHAMPINE)
            }),
            (Integrator::BogackiShampine, true) => repeat(self, |m, x, h, d| {
                m.rk_step::<3, true>(x, h, d, &BOGACKI_SHAMPINE)
            }),
            (Integrator::Rk4, false) => {
                repeat(self, |m, x, h, d| m.rk_step::<4, false>(x, h, d, &RK4))
            }
            (Integrator::Rk4, true) => {
                repeat(self, |m, x, h, d| m.rk_step::<4, true>(x, h, d, &RK4))
            }
            (Integrator::DormandPrince5, false) => repeat(self, |m, x, h, d| {
                m.rk_step::<6, false>(x, h, d, &DORMAND_PRINCE5)
            }),
            (Integrator::DormandPrince5, true) => repeat(self, |m, x, h, d| {
                m.rk_step::<6, true>(x, h, d, &DORMAND_PRINCE5)
            }),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Each tableau is consistent: explicit, the nodes are the row sums, the weights sum
    /// to the divisor (first order), and `sum b_i c_i = 1/2` (second order).
    fn check<const S: usize>(t: &Tableau<S>) {
        for (i, row) in t.a.iter().enumerate() {
            assert!(row[i..].iter().all(|&a| a == 0.0), "row {i} not explicit");
            let sum: f64 = row.iter().sum();
            assert!(
                (sum - t.c[i]).abs() < 1e-14,
                "row {i}: {sum} vs c {}",
                t.c[i]
            );
        }
        let b_sum: f64 = t.b.iter().sum::<f64>() / t.b_divisor;
        assert!((b_sum - 1.0).abs() < 1e-14, "weights sum to {b_sum}");
        let bc: f64 = t.b.iter().zip(&t.c).map(|(b, c)| b * c).sum::<f64>() / t.b_divisor;
        assert!((bc - 0.5).abs() < 1e-14, "sum b c = {bc}");
    }

    #[test]
    fn tableaus_are_consistent() {
        check(&BOGACKI_SHAMPINE);
        check(&RK4);
        check(&DORMAND_PRINCE5);
    }
}
