//! The PMSM load machine and its controller (authors-simulation.md §3.6).
//!
//! Electrical model: linear, isotropic, written in its own rotor frame (electrical angle
//! `n_p θ_m`, `n_p = 3`, same shaft angle as the RSM, no encoder offset); identical to the
//! authors' stationary-frame model `L di^s/dt = u^s - R i^s - n_p ω_m J ψ_PM [cos; sin]`:
//!
//! `L di/dt = u - R i - ω_el J (L i + [ψ_PM; 0])`, `m = 3/2 n_p ψ_PM i_q`.
//!
//! Its inverter is an average model (the period-average of the SVM duties times the
//! instantaneous DC-link voltage): the load machine only has to hold the speed, its current
//! ripple does not matter for the RSM.
//!
//! Controller, every control period `T_s` (function-call triggered with the RSM's):
//!
//! * speed reference through LPF1 (25 ms); measured speed `LPF2(LPF4(n_p ω_m)/n_p)`
//!   (5 ms, 8 ms); `ω̂_el = LPF3(LPF4(n_p ω_m))` (2.5 ms);
//! * speed PI `i_q* = sat(±i_max)(k_p e + ∫ k_i e + i_ff)`, Forward Euler, integrating only
//!   when the previous output was unsaturated; `i_d* = 0`. `i_ff = 0` as the authors;
//!   with `torque_feedforward` (not in the authors' model) `i_ff = -m̂_rsm / k_t`,
//!   `k_t = 3/2 n_p ψ_PM`, from the shaft torque sensor's reading of the RSM torque at the
//!   sampling instant, optionally through a Tustin LPF (same filter as LPF1-4);
//! * current PI per axis with feed-forward `ω̂_el J ([ψ_PM; 0] + L i)`, each component
//!   limited to ±350 V, `u = sat_disk(u_ff + u_PI)` (disk `u_dc/√3`), anti-windup flag from
//!   the total voltage;
//! * `dq -> αβ` with the angle `n_p θ_m + T_s ω̂_el`; the reference is applied over the next
//!   period, as on the RSM side (eq. 11).
//!
//! # Torque off
//!
//! [`PmsmController::set_torque_enabled`]`(false)` switches the load machine's torque off
//! (the HIL safe state): both current references are 0, the speed PI and the torque
//! feed-forward are out of the loop, and the current PIs' integrators are reset and held
//! at zero, so the current loop, proportional with its back-EMF feed-forward (at the
//! sampled speed instead of the filtered one, whose lag would leave a torque while the
//! shaft decelerates), drives the current, hence the torque, to zero with its time
//! constant `L / k_p` (0.5 ms with the authors' gains) after the one period of delay; with
//! that delay the authors' loop overshoots (from 58 N*m at 157 rad/s: about 15 % once,
//! below 5 % after 2.5 ms at 4 kHz) and is below 0.3 % of 58 N*m after 10 ms, wherever in
//! the scenario it is switched off (`tests/safe_state.rs`; an integrator left running would
//! unwind the decay's error with `k_p / k_i` and leave about 1.5 % of the torque for tens
//! of ms). This is regulated zero current, not pulse blocking: blocked pulses would
//! leave the freewheeling diodes, which this average inverter model does not have, to
//! force the current to zero (at the scenarios' speeds the line-to-line back-EMF peak,
//! `√3 n_p ω_m ψ_PM` ≈ 306 V at 157 rad/s, is below the DC link, so the diodes would end
//! the current within about a period too, returning the machine's magnetic energy to the
//! DC link). The shaft then coasts.

use nalgebra::Vector2;
use rsm_inverter::{
    alpha_beta_from_dq, alpha_beta_mean_from_duty, project_onto_disk, svm_from_alpha_beta,
};

use rsm_config::LoadMachineConfig;

use crate::lpf::TustinLpf;

/// Electrical parameters of the load machine.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PmsmParams {
    /// Pole pairs `n_p` (3).
    pub pole_pairs: f64,
    /// Stator resistance in ohm (0.15).
    pub stator_resistance_ohm: f64,
    /// Stator inductance in H (3.35e-3).
    pub stator_inductance_h: f64,
    /// Permanent-magnet flux linkage in Wb (0.3753).
    pub pm_flux_wb: f64,
}

impl PmsmParams {
    /// `di/dt` in A/s in the rotor frame for current `i_dq_a`, voltage `u_dq_v` and electrical
    /// speed `omega_el_rad_s`; `inverse_inductance_per_h` is `1 / stator_inductance_h`
    /// (the integrator computes it once, keeping the division out of its stages).
    #[inline]
    pub fn current_derivative_a_s(
        &self,
        i_dq_a: &Vector2<f64>,
        u_dq_v: &Vector2<f64>,
        omega_el_rad_s: f64,
        inverse_inductance_per_h: f64,
    ) -> Vector2<f64> {
        let l = self.stator_inductance_h;
        let psi = Vector2::new(l * i_dq_a.x + self.pm_flux_wb, l * i_dq_a.y);
        let j_psi = Vector2::new(-psi.y, psi.x);
        (u_dq_v - self.stator_resistance_ohm * i_dq_a - omega_el_rad_s * j_psi)
            * inverse_inductance_per_h
    }

    /// Electromagnetic torque in N*m: `3/2 n_p (ψ_d i_q - ψ_q i_d) = 3/2 n_p ψ_PM i_q`.
    #[inline]
    pub fn torque_nm(&self, i_dq_a: &Vector2<f64>) -> f64 {
        self.torque_constant_nm_per_a() * i_dq_a.y
    }

    /// `k_t = 3/2 n_p ψ_PM` in N*m/A.
    #[inline]
    pub fn torque_constant_nm_per_a(&self) -> f64 {
        1.5 * self.pole_pairs * self.pm_flux_wb
    }
}

/// The load machine's average inverter with the one period of delay of its commands
/// (eq. 11, as on the RSM side): the voltage reference computed at the sampling instant
/// `t_k` is applied over period `k+1`. Primed (the at-speed start), the first command is
/// applied at once, over period 0, so the machine holds the speed from the start.
#[derive(Clone, Copy, Debug, PartialEq)]
pub(crate) struct DelayedInverter {
    /// `Clarke(d)` (per volt of DC link) applied over the current period.
    applied_ab_per_v: Vector2<f64>,
    /// `Clarke(d)` of the last command, applied over the next period.
    next_ab_per_v: Vector2<f64>,
    /// Whether the next command is applied at once.
    prime: bool,
}

impl DelayedInverter {
    /// An inverter applying the zero vector; `prime`: the first command is applied at once.
    pub fn new(prime: bool) -> Self {
        Self {
            applied_ab_per_v: Vector2::zeros(),
            next_ab_per_v: Vector2::zeros(),
            prime,
        }
    }

    /// At a sampling instant: the stator-frame voltage reference `u_alpha_beta_v` of the
    /// controller at the DC-link voltage `u_dc_v` (SVM, period-average leg vector) becomes
    /// the next period's, the previous one the applied one (this one, when primed).
    #[inline]
    pub fn command(&mut self, u_alpha_beta_v: &Vector2<f64>, u_dc_v: f64) {
        let svm = svm_from_alpha_beta(u_alpha_beta_v, u_dc_v);
        let next = alpha_beta_mean_from_duty(&svm.duty_abc, 1.0);
        self.applied_ab_per_v = if self.prime {
            self.prime = false;
            next
        } else {
            self.next_ab_per_v
        };
        self.next_ab_per_v = next;
    }

    /// `Clarke(d)` (per volt of DC link) applied over the current period.
    pub fn applied_ab_per_v(&self) -> Vector2<f64> {
        self.applied_ab_per_v
    }
}

/// PI with the authors' anti-windup: Forward Euler integration of `k_i e`, enabled only
/// when the previous output was unsaturated (relational operator, then a one-step delay).
#[derive(Clone, Copy, Debug, PartialEq)]
struct AntiWindupPi {
    kp: f64,
    ki_ts: f64,
    integral: f64,
    previous_unsaturated: bool,
}

impl AntiWindupPi {
    fn new(kp: f64, ki: f64, sample_time_s: f64) -> Self {
        Self {
            kp,
            ki_ts: ki * sample_time_s,
            integral: 0.0,
            previous_unsaturated: true,
        }
    }

    /// The unsaturated output `k_p e + I_k`.
    fn output(&self, error: f64) -> f64 {
        self.kp * error + self.integral
    }

    /// Forward Euler update after the output of this step was (or was not) saturated.
    fn advance(&mut self, error: f64, saturated: bool) {
        if self.previous_unsaturated {
            self.integral += self.ki_ts * error;
        }
        self.previous_unsaturated = !saturated;
    }
}

/// What the load machine's controller decided in one period.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct PmsmCommand {
    /// Voltage reference for the next period in the stator frame (alpha, beta) in V.
    pub u_alpha_beta_v: Vector2<f64>,
    /// q-current reference in A (the speed PI output).
    pub i_q_ref_a: f64,
    /// Filtered speed reference in rad/s.
    pub speed_ref_filtered_rad_s: f64,
    /// Measured (filtered) speed in rad/s.
    pub speed_measured_rad_s: f64,
    /// The torque feed-forward's share of the q-current reference in A (0 when off).
    pub i_q_feedforward_a: f64,
}

/// The load machine's speed and current control.
#[derive(Clone, Debug, PartialEq)]
pub struct PmsmController {
    machine: PmsmParams,
    sample_time_s: f64,
    current_limit_a: f64,
    feedforward_limit_v: f64,
    lpf_speed_ref: TustinLpf,
    lpf_speed_pre: TustinLpf,
    lpf_speed: TustinLpf,
    lpf_omega_el: TustinLpf,
    /// The torque feed-forward's filter, `None` when the feed-forward is off.
    lpf_torque: Option<TustinLpf>,
    speed_pi: AntiWindupPi,
    current_pi_d: AntiWindupPi,
    current_pi_q: AntiWindupPi,
    /// Whether the machine produces torque (false: zero-current control, see the module's
    /// "Torque off").
    torque_enabled: bool,
}

impl AntiWindupPi {
    /// Back to the state at construction: integral 0, previous output unsaturated.
    fn reset(&mut self) {
        self.integral = 0.0;
        self.previous_unsaturated = true;
    }
}

impl PmsmController {
    /// A controller at rest in the steady state of the shaft speed `omega_m_rad_s` (every
    /// filter settled, integrators zero: no load).
    pub fn new(
        machine: PmsmParams,
        params: &LoadMachineConfig,
        sample_time_s: f64,
        omega_m_rad_s: f64,
    ) -> Self {
        let lpf = |t_f: f64| TustinLpf::new(t_f, sample_time_s, f64::INFINITY);
        let mut controller = Self {
            machine,
            sample_time_s,
            current_limit_a: params.q_current_limit_a,
            feedforward_limit_v: params.feedforward_voltage_limit_v,
            lpf_speed_ref: lpf(params.speed_ref_filter_time_constant_s),
            lpf_speed_pre: lpf(params.speed_measurement_filter_time_constant_s),
            lpf_speed: lpf(params.speed_feedback_filter_time_constant_s),
            lpf_omega_el: lpf(params.feedforward_speed_filter_time_constant_s),
            lpf_torque: params
                .torque_feedforward
                .then(|| lpf(params.torque_feedforward_filter_time_constant_s)),
            speed_pi: AntiWindupPi::new(
                params.speed_kp_a_s_per_rad,
                params.speed_ki_a_per_rad,
                sample_time_s,
            ),
            current_pi_d: AntiWindupPi::new(
                params.current_kp_v_per_a,
                params.current_ki_v_per_a_s,
                sample_time_s,
            ),
            current_pi_q: AntiWindupPi::new(
                params.current_kp_v_per_a,
                params.current_ki_v_per_a_s,
                sample_time_s,
            ),
            torque_enabled: true,
        };
        let omega_el = machine.pole_pairs * omega_m_rad_s;
        controller.lpf_speed_ref.reset(omega_m_rad_s);
        controller.lpf_speed_pre.reset(omega_el);
        controller.lpf_speed.reset(omega_m_rad_s);
        controller.lpf_omega_el.reset(omega_el);
        controller
    }

    /// Whether the torque feed-forward is on (it then needs the torque reading).
    pub fn torque_feedforward(&self) -> bool {
        self.lpf_torque.is_some()
    }

    /// Switches the machine's torque on or off (see the module's "Torque off"); takes
    /// effect at the next [`PmsmController::update`]. Switching off resets the speed and
    /// current PI integrators, so switching on again starts the speed loop from rest (no
    /// bumpless transfer). No allocation.
    pub fn set_torque_enabled(&mut self, enabled: bool) {
        if self.torque_enabled && !enabled {
            self.speed_pi.reset();
            self.current_pi_d.reset();
            self.current_pi_q.reset();
        }
        self.torque_enabled = enabled;
    }

    /// Whether the machine produces torque (see [`PmsmController::set_torque_enabled`]).
    pub fn torque_enabled(&self) -> bool {
        self.torque_enabled
    }

    /// One control period at the sampling instant: exact current `i_dq_a` (rotor frame),
    /// shaft angle and speed, speed reference, measured DC-link voltage, and the torque
    /// sensor's reading of the RSM torque (used by the torque feed-forward only). Returns
    /// the voltage reference to apply over the next period.
    pub fn update(
        &mut self,
        i_dq_a: &Vector2<f64>,
        theta_m_rad: f64,
        omega_m_rad_s: f64,
        speed_ref_rad_s: f64,
        u_dc_v: f64,
        rsm_torque_measured_nm: f64,
    ) -> PmsmCommand {
        let n_p = self.machine.pole_pairs;
        let speed_ref = self.lpf_speed_ref.update(speed_ref_rad_s);
        let omega_el_pre = self.lpf_speed_pre.update(n_p * omega_m_rad_s);
        let speed_measured = self.lpf_speed.update(omega_el_pre / n_p);
        let omega_el_hat = self.lpf_omega_el.update(omega_el_pre);

        // Speed PI (+ torque feed-forward) -> q-current reference (0 with the torque off).
        let i_q_feedforward = self.lpf_torque.as_mut().map_or(0.0, |lpf| {
            -lpf.update(rsm_torque_measured_nm) / self.machine.torque_constant_nm_per_a()
        });
        let (i_q_ref, i_q_feedforward) = if self.torque_enabled {
            let speed_error = speed_ref - speed_measured;
            let i_q_unsat = self.speed_pi.output(speed_error) + i_q_feedforward;
            let i_q_ref = i_q_unsat.clamp(-self.current_limit_a, self.current_limit_a);
            self.speed_pi.advance(speed_error, i_q_ref != i_q_unsat);
            (i_q_ref, i_q_feedforward)
        } else {
            (0.0, 0.0)
        };

        // Current PI with feed-forward, disk limit on the total voltage.
        let i_ref = Vector2::new(0.0, i_q_ref);
        let error = i_ref - i_dq_a;
        let l = self.machine.stator_inductance_h;
        let limit = self.feedforward_limit_v;
        // The back-EMF feed-forward's speed: the filtered one (the authors'), or with the
        // torque off the speed as sampled, so that the filters' lag while the shaft
        // decelerates leaves no torque (the loop only has to hold zero current).
        let omega_el_feedforward = if self.torque_enabled {
            omega_el_hat
        } else {
            n_p * omega_m_rad_s
        };
        let u_ff = (omega_el_feedforward
            * Vector2::new(-l * i_dq_a.y, self.machine.pm_flux_wb + l * i_dq_a.x))
        .map(|u| u.clamp(-limit, limit));
        let u_total = u_ff
            + Vector2::new(
                self.current_pi_d.output(error.x),
                self.current_pi_q.output(error.y),
            );
        let (u_dq, saturated) = project_onto_disk(&u_total, u_dc_v);
        // With the torque off the integrators stay at zero (reset at the switch): the
        // back-EMF feed-forward holds zero current, and an integral of the decay's error
        // would unwind with k_p / k_i, leaving a tail of the torque for tens of ms.
        if self.torque_enabled {
            self.current_pi_d.advance(error.x, saturated);
            self.current_pi_q.advance(error.y, saturated);
        }

        let angle = n_p * theta_m_rad + self.sample_time_s * omega_el_hat;
        PmsmCommand {
            u_alpha_beta_v: alpha_beta_from_dq(&u_dq, angle),
            i_q_ref_a: i_q_ref,
            speed_ref_filtered_rad_s: speed_ref,
            speed_measured_rad_s: speed_measured,
            i_q_feedforward_a: i_q_feedforward,
        }
    }
}
