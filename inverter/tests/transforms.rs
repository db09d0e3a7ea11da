//! Clarke (eq. 12, kappa = 2/3) and Park (eq. 13) transforms.

mod common;

use std::f64::consts::PI;

use approx::assert_abs_diff_eq;
use common::Rng;
use nalgebra::{Matrix2, Vector2, Vector3};
use rsm_inverter::{
    abc_from_alpha_beta, alpha_beta_from_abc, alpha_beta_from_dq, dq_from_alpha_beta, rotate,
};

#[test]
fn clarke_round_trip_and_zero_sequence_free_inverse() {
    let mut rng = Rng::new(1);
    for _ in 0..10_000 {
        let u_ab = Vector2::new(rng.uniform(-1e3, 1e3), rng.uniform(-1e3, 1e3));
        let abc = abc_from_alpha_beta(&u_ab);
        assert_abs_diff_eq!(abc.sum(), 0.0, epsilon = 1e-12);
        assert_abs_diff_eq!(alpha_beta_from_abc(&abc), u_ab, epsilon = 1e-12);

        // abc -> alpha-beta -> abc removes exactly the zero sequence.
        let u_abc = Vector3::new(
            rng.uniform(-1e3, 1e3),
            rng.uniform(-1e3, 1e3),
            rng.uniform(-1e3, 1e3),
        );
        let zero_sequence = u_abc.sum() / 3.0;
        let back = abc_from_alpha_beta(&alpha_beta_from_abc(&u_abc));
        assert_abs_diff_eq!(
            back,
            u_abc - Vector3::repeat(zero_sequence),
            epsilon = 1e-12
        );
        // A pure common mode has no alpha-beta component.
        let common_mode = alpha_beta_from_abc(&Vector3::repeat(u_abc.x));
        assert_abs_diff_eq!(common_mode, Vector2::zeros(), epsilon = 1e-12);
    }
}

#[test]
fn clarke_matches_eq_12_matrix() {
    // Eq. 12 with kappa = 2/3, written as in the paper: kappa [1/2 0 -1/2; 0 sqrt3/2 0] * D,
    // applied here to arbitrary phase values instead of u_dc * s.
    let kappa = 2.0 / 3.0;
    let left = nalgebra::Matrix2x3::new(0.5, 0.0, -0.5, 0.0, 3.0_f64.sqrt() / 2.0, 0.0);
    let diff = nalgebra::Matrix3::new(1.0, -1.0, 0.0, 0.0, 1.0, -1.0, -1.0, 0.0, 1.0);
    let mut rng = Rng::new(2);
    for _ in 0..1000 {
        let u_abc = Vector3::new(
            rng.uniform(-1e3, 1e3),
            rng.uniform(-1e3, 1e3),
            rng.uniform(-1e3, 1e3),
        );
        let reference = kappa * left * diff * u_abc;
        assert_abs_diff_eq!(alpha_beta_from_abc(&u_abc), reference, epsilon = 1e-12);
    }
}

#[test]
fn clarke_is_amplitude_invariant() {
    let mut rng = Rng::new(3);
    for _ in 0..10_000 {
        let amplitude = rng.uniform(0.0, 1e3);
        let angle = rng.angle();
        let balanced = Vector3::new(
            amplitude * angle.cos(),
            amplitude * (angle - 2.0 * PI / 3.0).cos(),
            amplitude * (angle + 2.0 * PI / 3.0).cos(),
        );
        let u_ab = alpha_beta_from_abc(&balanced);
        assert_abs_diff_eq!(u_ab.norm(), amplitude, epsilon = 1e-12 * amplitude.max(1.0));
        // Phase a is aligned with alpha: the space vector has the phase angle.
        assert_abs_diff_eq!(u_ab, common::polar(amplitude, angle), epsilon = 1e-9);
    }
}

#[test]
fn park_matches_eq_13_and_round_trips() {
    let mut rng = Rng::new(4);
    for _ in 0..10_000 {
        let u_ab = Vector2::new(rng.uniform(-1e3, 1e3), rng.uniform(-1e3, 1e3));
        let angle = rng.uniform(-100.0, 100.0);
        let t_p_inverse = Matrix2::new(angle.cos(), angle.sin(), -angle.sin(), angle.cos());
        let u_dq = dq_from_alpha_beta(&u_ab, angle);
        assert_abs_diff_eq!(u_dq, t_p_inverse * u_ab, epsilon = 1e-12);
        assert_abs_diff_eq!(alpha_beta_from_dq(&u_dq, angle), u_ab, epsilon = 1e-12);
        assert_abs_diff_eq!(u_dq.norm(), u_ab.norm(), epsilon = 1e-12);

        let u_dq = Vector2::new(rng.uniform(-1e3, 1e3), rng.uniform(-1e3, 1e3));
        let u_ab = alpha_beta_from_dq(&u_dq, angle);
        assert_abs_diff_eq!(dq_from_alpha_beta(&u_ab, angle), u_dq, epsilon = 1e-12);
    }
}

#[test]
fn park_of_rotating_vector_is_constant() {
    // A vector rotating with the frame angle is constant in dq; d is along the angle.
    let mut rng = Rng::new(5);
    let u_dq = Vector2::new(rng.uniform(-300.0, 300.0), rng.uniform(-300.0, 300.0));
    for _ in 0..1000 {
        let angle = rng.angle();
        let u_ab = rotate(&u_dq, angle);
        assert_abs_diff_eq!(dq_from_alpha_beta(&u_ab, angle), u_dq, epsilon = 1e-12);
    }
    assert_abs_diff_eq!(
        alpha_beta_from_dq(&Vector2::new(1.0, 0.0), PI / 2.0),
        Vector2::new(0.0, 1.0),
        epsilon = 1e-15
    );
}

#[test]
fn rotate_composes_and_is_counter_clockwise() {
    let mut rng = Rng::new(6);
    for _ in 0..1000 {
        let v = Vector2::new(rng.uniform(-1.0, 1.0), rng.uniform(-1.0, 1.0));
        let (a, b) = (rng.angle(), rng.angle());
        assert_abs_diff_eq!(
            rotate(&rotate(&v, a), b),
            rotate(&v, a + b),
            epsilon = 1e-12
        );
        let expected = common::polar(v.norm(), v.y.atan2(v.x) + a);
        assert_abs_diff_eq!(rotate(&v, a), expected, epsilon = 1e-12);
    }
}

#[test]
fn non_finite_input_does_not_panic() {
    let nan = Vector2::new(f64::NAN, 1.0);
    assert!(
        alpha_beta_from_abc(&Vector3::new(f64::NAN, 0.0, 0.0))
            .x
            .is_nan()
    );
    assert!(abc_from_alpha_beta(&nan).x.is_nan());
    assert!(
        dq_from_alpha_beta(&Vector2::new(1.0, 0.0), f64::INFINITY)
            .x
            .is_nan()
    );
    assert!(alpha_beta_from_dq(&nan, 0.3).x.is_nan());
}
