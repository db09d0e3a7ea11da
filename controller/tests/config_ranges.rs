//! One range per key: for a value outside the range of a `[controller]` key, the
//! configuration's problem ([`Config::problems`]) and the consumer's error (PI gains, EKF,
//! speed filter, NMPC settings built from the same configuration) name the same key and
//! give the same reason, because both test the value against the same constant of
//! `rsm_config`.

use rsm_config::Config;
use rsm_controller::collocation::{CollocationSetupError, Gl2Integrator, NewtonSettings};
use rsm_controller::ekf::{Ekf, EkfSetupError};
use rsm_controller::nmpc::{NmpcError, NmpcSettings};
use rsm_controller::pi::{PiGains, PiSetupError};
use rsm_controller::references::{ReferenceSetupError, SpeedFilter};

/// `(key, reason)` of every error the consumers of `[controller]` report for `config`
/// (which skipped [`Config::problems`]).
fn consumer_errors(config: &Config) -> Vec<(String, String)> {
    let period_s = config.run.period_s();
    let mut errors = Vec::new();
    if let Err(PiSetupError::Parameter { field, reason, .. }) =
        PiGains::from_config(&config.controller.pi, period_s)
    {
        errors.push((field.to_owned(), reason));
    }
    let integrator = match Gl2Integrator::new(
        period_s,
        config.controller.model.stator_resistance_ohm,
        NewtonSettings::default(),
    ) {
        Ok(integrator) => integrator,
        Err(CollocationSetupError::Resistance { reason, .. }) => {
            errors.push(("controller.model.stator_resistance_ohm".to_owned(), reason));
            return errors;
        }
        Err(other) => panic!("unexpected integrator error {other}"),
    };
    if let Err(EkfSetupError::Covariance {
        field,
        index,
        reason,
        ..
    }) = Ekf::new(&config.controller.ekf, integrator)
    {
        errors.push((format!("controller.ekf.{field}[{index}]"), reason));
    }
    if let Err(ReferenceSetupError::Parameter { field, reason, .. }) = SpeedFilter::new(
        2.0,
        period_s,
        config.controller.references.speed_filter_time_constant_s,
    ) {
        errors.push((field.to_owned(), reason));
    }
    match NmpcSettings::from_config(&config.controller.nmpc, period_s) {
        Ok(_) => {}
        Err(NmpcError::Setting { field, reason, .. }) => {
            errors.push((format!("controller.nmpc.{field}"), reason));
        }
        Err(NmpcError::Config(problem)) => errors.push((problem.key, problem.reason)),
        Err(other) => panic!("unexpected NMPC error {other}"),
    }
    errors
}

/// The key a case makes bad and how.
type Case = (&'static str, fn(&mut Config));

/// A bad value for each key the controller's consumers check.
#[test]
fn configuration_and_consumers_give_the_same_reason() {
    let cases: [Case; 19] = [
        ("controller.model.stator_resistance_ohm", |c| {
            c.controller.model.stator_resistance_ohm = 0.0;
        }),
        ("controller.model.stator_resistance_ohm", |c| {
            c.controller.model.stator_resistance_ohm = 250.0;
        }),
        ("controller.pi.bandwidth_rad_s", |c| {
            c.controller.pi.bandwidth_rad_s = 0.0;
        }),
        ("controller.pi.bandwidth_rad_s", |c| {
            c.controller.pi.bandwidth_rad_s = 2e5;
        }),
        ("controller.pi.integral_gain_v_per_a_s", |c| {
            c.controller.pi.integral_gain_v_per_a_s = -1.0;
        }),
        ("controller.pi.integral_gain_v_per_a_s", |c| {
            c.controller.pi.integral_gain_v_per_a_s = f64::NAN;
        }),
        ("controller.pi.stator_resistance_ohm", |c| {
            c.controller.pi.stator_resistance_ohm = 0.0;
        }),
        ("controller.pi.stator_resistance_ohm", |c| {
            c.controller.pi.stator_resistance_ohm = 101.0;
        }),
        ("controller.ekf.process_noise_diag[2]", |c| {
            c.controller.ekf.process_noise_diag[2] = 0.0;
        }),
        ("controller.ekf.measurement_noise_diag[1]", |c| {
            c.controller.ekf.measurement_noise_diag[1] = f64::INFINITY;
        }),
        ("controller.ekf.initial_covariance_diag[0]", |c| {
            c.controller.ekf.initial_covariance_diag[0] = 2e12;
        }),
        ("controller.references.speed_filter_time_constant_s", |c| {
            c.controller.references.speed_filter_time_constant_s = -1e-3;
        }),
        ("controller.references.speed_filter_time_constant_s", |c| {
            c.controller.references.speed_filter_time_constant_s = 11.0;
        }),
        ("controller.nmpc.shooting_intervals", |c| {
            c.controller.nmpc.shooting_intervals = 0;
        }),
        ("controller.nmpc.shooting_intervals", |c| {
            c.controller.nmpc.shooting_intervals = 21;
        }),
        ("controller.nmpc.horizon_s", |c| {
            c.controller.nmpc.horizon_s = f64::NAN;
        }),
        ("controller.nmpc.newton_tolerance", |c| {
            c.controller.nmpc.newton_tolerance = 0.0;
        }),
        ("controller.nmpc.qp_max_iterations", |c| {
            c.controller.nmpc.qp_max_iterations = 1001;
        }),
        ("controller.nmpc.terminal_weight_flux", |c| {
            c.controller.nmpc.terminal_cost = rsm_config::TerminalCost::Explicit;
            c.controller.nmpc.terminal_weight_flux = Some(-1.0);
        }),
    ];
    assert!(Config::default().problems().is_empty());
    assert!(consumer_errors(&Config::default()).is_empty());
    for (key, set) in cases {
        let mut config = Config::default();
        set(&mut config);
        let problems = config.problems();
        let [problem] = problems.as_slice() else {
            panic!("{key}: not exactly one problem: {problems:?}");
        };
        assert_eq!(problem.key, key);
        let errors = consumer_errors(&config);
        assert_eq!(
            errors,
            vec![(key.to_owned(), problem.reason.clone())],
            "{key} = {}",
            problem.value
        );
    }
}
