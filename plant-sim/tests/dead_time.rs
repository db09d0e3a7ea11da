//! Dead time of the switching inverter: each leg's on-time changes by `-sign(i_x) t_d`, so
//! the period-average leg voltage errs by `-sign(i_x) (t_d / T) u_dc` (the classic
//! current-sign-dependent error). Checked at standstill (ideal speed source at 0 rad/s,
//! where the rotor frame does not turn within a period), with currents of constant sign, to
//! rounding: the switching instants are exact, not quantised to the integration step.

mod common;

use nalgebra::{Vector2, Vector3};
use rsm_config::VsiModel;
use rsm_inverter::{
    abc_from_alpha_beta, alpha_beta_from_abc, alpha_beta_from_dq, alpha_beta_mean_from_duty,
};
use rsm_plant::{Plant, ShaftMode};

#[test]
fn dead_time_error_is_minus_sign_of_current_times_td_over_t() {
    let (mut config, machine) = common::default_setup();
    config.plant.vsi = VsiModel::Switching;
    config.plant.start.rotor_angle_rad = 0.3;
    for dead_time_s in [0.0, 3e-6] {
        config.plant.dead_time_s = dead_time_s;
        let mut plant = Plant::with_shaft_mode(&config, &machine, 0.0, ShaftMode::SpeedSource)
            .expect("plant builds");
        let period = plant.period_s();
        let mut tracker = common::FluxTracker::new(&machine, period);
        let i_ref = Vector2::new(12.0, -7.0);
        let mut applied = common::zero_actuation();
        let mut pending = tracker.actuation(&plant.truth(), &i_ref);
        let mut checked = 0;
        for k in 0..300 {
            let before = plant.truth();
            let (_m, truth) = plant.step(&applied, 0.0);
            if k >= 200 {
                let theta_el = 2.0 * before.theta_m_rad;
                let i_abc = abc_from_alpha_beta(&alpha_beta_from_dq(
                    &Vector2::from(before.i_dq_a),
                    theta_el,
                ));
                assert!(
                    i_abc.iter().all(|i| i.abs() > 1.0),
                    "currents away from zero"
                );
                let duty = Vector3::from(applied.duty_abc);
                let error_abc = i_abc.map(|i| -i.signum() * dead_time_s / period * 556.0);
                let expected =
                    alpha_beta_mean_from_duty(&duty, 556.0) + alpha_beta_from_abc(&error_abc);
                let applied_ab = alpha_beta_from_dq(&Vector2::from(truth.u_applied_dq_v), theta_el);
                assert!(
                    (applied_ab - expected).amax() < 1e-9,
                    "t_d = {dead_time_s}: applied {applied_ab:?} vs expected {expected:?}"
                );
                checked += 1;
            }
            applied = pending;
            pending = tracker.actuation(&truth, &i_ref);
        }
        assert_eq!(checked, 100);
    }
}
