//! The GL2 collocation step of the flux DAE (eq. 3): exactness for a linear map, the
//! implicit-function-theorem sensitivities against central finite differences, order-2
//! convergence against a fine-step reference integrator, and the guarded Newton solve.

mod estimation_support;

use estimation_support::{CoEnergyFlux, LinearFlux, j, reference_current_after};
use nalgebra::{Matrix2, Vector2};
use rsm_controller::collocation::{
    CollocationError, CollocationSetupError, Gl2Integrator, NewtonSettings, StepInputs,
};
use rsm_machine::FluxModel;
use rsm_machine::greybox::{GreyBoxFile, GreyBoxFlux};

const T_S: f64 = 250e-6;
const R_S: f64 = 0.4;

/// The fitted grey-box model the NMPC and the EKF use (config/greybox_fit.toml).
fn greybox() -> GreyBoxFlux {
    let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../config/greybox_fit.toml");
    GreyBoxFile::load(&path).expect("grey-box fit loads").flux()
}

fn integrator(h: f64) -> Gl2Integrator {
    Gl2Integrator::new(h, R_S, NewtonSettings::default()).expect("valid integrator")
}

/// Operating points (flux from a current, voltage, disturbance, electrical speed) spanning
/// motoring, generating, field weakening and standstill.
fn operating_points<F: FluxModel>(model: &F) -> Vec<StepInputs> {
    let cases = [
        ((16.45, 31.99), (-250.0, 160.0), (3.0, -2.0), 314.0),
        ((-5.0, -20.0), (120.0, -80.0), (0.0, 0.0), 330.0),
        ((30.0, -10.0), (50.0, 300.0), (-10.0, 5.0), -314.0),
        ((0.0, 0.0), (10.0, 10.0), (0.0, 0.0), 0.0),
        ((-35.0, 38.0), (-300.0, -150.0), (20.0, 20.0), 100.0),
    ];
    cases
        .iter()
        .map(|&((id, iq), (ud, uq), (vd, vq), w)| StepInputs {
            psi_dq_wb: model.psi_dq_wb(&Vector2::new(id, iq)),
            u_dq_v: Vector2::new(ud, uq),
            v_dq_v: Vector2::new(vd, vq),
            omega_el_rad_s: w,
        })
        .collect()
}

fn psi_next<F: FluxModel>(g: &Gl2Integrator, model: &F, inputs: &StepInputs) -> Vector2<f64> {
    g.step(model, inputs, &Vector2::zeros())
        .expect("step converges")
        .psi_next_dq_wb
}

/// For psi = L i with constant L the DAE is the linear ODE d psi/dt = A psi + b with
/// A = -R L^-1 - omega J, b = u + v, and one GL2 step is the implicit midpoint rule
/// psi_next = (I - h/2 A)^-1 ((I + h/2 A) psi_0 + h b).
#[test]
fn linear_model_step_equals_implicit_midpoint_formula() {
    let l = Matrix2::new(0.09, 0.004, 0.004, 0.03);
    let model = LinearFlux(l);
    for h in [T_S, 1.6e-3] {
        let g = integrator(h);
        for inputs in operating_points(&model) {
            let step = g
                .step(&model, &inputs, &Vector2::new(3.0, -7.0))
                .expect("step converges");
            let a = -l.try_inverse().expect("regular") * R_S - j() * inputs.omega_el_rad_s;
            let b = inputs.u_dq_v + inputs.v_dq_v;
            let lhs = Matrix2::identity() - a * (0.5 * h);
            let rhs = (Matrix2::identity() + a * (0.5 * h)) * inputs.psi_dq_wb + b * h;
            let expected = lhs.try_inverse().expect("regular") * rhs;
            let err = (step.psi_next_dq_wb - expected).amax();
            assert!(err < 1e-12, "h = {h}: |psi_next - midpoint| = {err:e} Wb");
            // The sensitivity with respect to psi_0 is the midpoint transition matrix.
            let phi = lhs.try_inverse().expect("regular") * (Matrix2::identity() + a * (0.5 * h));
            let err = (step.d_psi_next_d_psi - phi).amax();
            assert!(err < 1e-12, "h = {h}: |d psi_next/d psi_0 - Phi| = {err:e}");
        }
    }
}

/// Every sensitivity of the full step against central differences of the full step
/// (each perturbed step solved to convergence from a cold start).
#[test]
fn sensitivities_match_central_differences() {
    check_sensitivities(&CoEnergyFlux);
    check_sensitivities(&greybox());
}

fn check_sensitivities<F: FluxModel>(model: &F) {
    for h in [T_S, 1.6e-3] {
        let g = integrator(h);
        for inputs in operating_points(model) {
            let step = g
                .step(model, &inputs, &Vector2::zeros())
                .expect("step converges");
            let d_psi = 1e-6;
            let d_u = 1e-3;
            let d_w = 1e-3;
            for c in 0..2 {
                let mut plus = inputs;
                let mut minus = inputs;
                plus.psi_dq_wb[c] += d_psi;
                minus.psi_dq_wb[c] -= d_psi;
                let fd = (psi_next(&g, model, &plus) - psi_next(&g, model, &minus)) / (2.0 * d_psi);
                let err = (fd - step.d_psi_next_d_psi.column(c)).amax();
                assert!(
                    err < 1e-6,
                    "h = {h}, d psi_next/d psi_{c}: FD error {err:e}"
                );

                let mut plus = inputs;
                let mut minus = inputs;
                plus.u_dq_v[c] += d_u;
                minus.u_dq_v[c] -= d_u;
                let fd = (psi_next(&g, model, &plus) - psi_next(&g, model, &minus)) / (2.0 * d_u);
                let err = (fd - step.d_psi_next_d_u.column(c)).amax();
                let scale = step.d_psi_next_d_u.amax();
                assert!(
                    err < 1e-6 * scale,
                    "h = {h}, d psi_next/d u_{c}: FD error {err:e}"
                );

                let mut plus = inputs;
                let mut minus = inputs;
                plus.v_dq_v[c] += d_u;
                minus.v_dq_v[c] -= d_u;
                let fd = (psi_next(&g, model, &plus) - psi_next(&g, model, &minus)) / (2.0 * d_u);
                let err = (fd - step.d_psi_next_d_v().column(c)).amax();
                assert!(
                    err < 1e-6 * scale,
                    "h = {h}, d psi_next/d v_{c}: FD error {err:e}"
                );
            }
            let mut plus = inputs;
            let mut minus = inputs;
            plus.omega_el_rad_s += d_w;
            minus.omega_el_rad_s -= d_w;
            let fd = (psi_next(&g, model, &plus) - psi_next(&g, model, &minus)) / (2.0 * d_w);
            let err = (fd - step.d_psi_next_d_omega).amax();
            let scale = step.d_psi_next_d_omega.amax().max(1e-9);
            assert!(
                err < 1e-6 * scale,
                "h = {h}, d psi_next/d omega: FD error {err:e}"
            );
        }
    }
}

/// Flux after `duration` by `n` GL2 steps, each warm-started from the previous stage current.
fn gl2_flux_after<F: FluxModel>(
    model: &F,
    inputs: &StepInputs,
    duration: f64,
    n: usize,
) -> Vector2<f64> {
    let g = integrator(duration / n as f64);
    let mut x = *inputs;
    let mut warm = Vector2::zeros();
    for _ in 0..n {
        let step = g.step(model, &x, &warm).expect("step converges");
        x.psi_dq_wb = step.psi_next_dq_wb;
        warm = step.i_stage_dq_a;
    }
    x.psi_dq_wb
}

/// Against RK4 with a 1e-7 s step on the current form of the DAE: the error of GL2 falls
/// by 4 per halving of the step (order 2), and one step of T_s = 250 us is accurate to a
/// small fraction of the flux change over the step.
#[test]
fn converges_with_order_two_against_fine_step_reference() {
    check_order_two(&CoEnergyFlux);
    check_order_two(&greybox());
}

fn check_order_two<F: FluxModel>(model: &F) {
    let duration = 1.6e-3;
    let cases = [
        ((16.45, 31.99), (-250.0, 160.0), 314.0),
        ((-5.0, -20.0), (120.0, -80.0), 330.0),
        ((30.0, -10.0), (50.0, 300.0), -314.0),
    ];
    for ((id, iq), (ud, uq), w) in cases {
        let i0 = Vector2::new(id, iq);
        let inputs = StepInputs {
            psi_dq_wb: model.psi_dq_wb(&i0),
            u_dq_v: Vector2::new(ud, uq),
            v_dq_v: Vector2::zeros(),
            omega_el_rad_s: w,
        };
        let i_ref = reference_current_after(model, i0, inputs.u_dq_v, w, R_S, duration, 1e-7);
        let psi_ref = model.psi_dq_wb(&i_ref);
        let errors: Vec<f64> = [2, 4, 8, 16, 32]
            .iter()
            .map(|&n| (gl2_flux_after(model, &inputs, duration, n) - psi_ref).norm())
            .collect();
        for pair in errors.windows(2) {
            let ratio = pair[0] / pair[1];
            assert!(
                (3.5..4.5).contains(&ratio),
                "case i0 = {i0:?}: error ratio {ratio} per halving (errors {errors:?})"
            );
        }
        // One step of T_s against the reference over T_s.
        let i_ref = reference_current_after(model, i0, inputs.u_dq_v, w, R_S, T_S, 1e-7);
        let psi_ref = model.psi_dq_wb(&i_ref);
        let psi_gl2 = gl2_flux_after(model, &inputs, T_S, 1);
        let change = (psi_ref - inputs.psi_dq_wb).norm();
        let err = (psi_gl2 - psi_ref).norm();
        assert!(
            err < 2e-3 * change,
            "case i0 = {i0:?}: one T_s step error {err:e} Wb vs flux change {change:e} Wb"
        );
    }
}

/// From warm starts far from the solution (including outside the FEM range) the guarded
/// Newton solve reaches the same root as from the previous-sample warm start.
#[test]
fn newton_from_poor_warm_start_converges_to_the_same_root() {
    check_poor_warm_start(&CoEnergyFlux);
    check_poor_warm_start(&greybox());
}

fn check_poor_warm_start<F: FluxModel>(model: &F) {
    let g = integrator(T_S);
    for inputs in operating_points(model) {
        let good = g
            .step(model, &inputs, &Vector2::zeros())
            .expect("step converges");
        let good = g
            .step(model, &inputs, &good.i_stage_dq_a)
            .expect("step converges");
        assert_eq!(good.iterations, 0, "a converged warm start needs no step");
        for warm in [(40.0, -40.0), (-40.0, 40.0), (120.0, 90.0), (-200.0, -5.0)] {
            let poor = g
                .step(model, &inputs, &Vector2::new(warm.0, warm.1))
                .expect("step converges from a poor warm start");
            assert!(poor.iterations > 0);
            let err = (poor.psi_next_dq_wb - good.psi_next_dq_wb).amax();
            assert!(
                err < 1e-11,
                "warm start {warm:?}: different root, |diff| = {err:e} Wb"
            );
            let err = (poor.i_stage_dq_a - good.i_stage_dq_a).amax();
            assert!(
                err < 1e-8,
                "warm start {warm:?}: different stage current, {err:e} A"
            );
        }
    }
}

/// The iteration cap is reported, not silently exceeded.
#[test]
fn iteration_cap_reports_non_convergence() {
    let model = CoEnergyFlux;
    let settings = NewtonSettings {
        max_iterations: 1,
        ..NewtonSettings::default()
    };
    let g = Gl2Integrator::new(T_S, R_S, settings).expect("valid integrator");
    let inputs = operating_points(&model)[0];
    match g.step(&model, &inputs, &Vector2::new(-40.0, -40.0)) {
        Err(CollocationError::NotConverged {
            iterations,
            residual_wb,
        }) => {
            assert_eq!(iterations, 1);
            assert!(residual_wb > settings.tolerance_wb);
        }
        other => panic!("expected NotConverged, got {other:?}"),
    }
}

#[test]
fn non_finite_input_is_reported() {
    let model = CoEnergyFlux;
    let g = integrator(T_S);
    let mut inputs = operating_points(&model)[0];
    inputs.u_dq_v.x = f64::NAN;
    assert_eq!(
        g.step(&model, &inputs, &Vector2::zeros()),
        Err(CollocationError::NonFinite)
    );
}

#[test]
fn invalid_setup_is_rejected() {
    assert_eq!(
        Gl2Integrator::new(0.0, R_S, NewtonSettings::default()),
        Err(CollocationSetupError::Step(0.0))
    );
    // The configuration's range of controller.model.stator_resistance_ohm: (0, 100].
    for (r_s_ohm, reason) in [
        (-0.1, "must be > 0"),
        (0.0, "must be > 0"),
        (101.0, "must be <= 100"),
    ] {
        assert_eq!(
            Gl2Integrator::new(T_S, r_s_ohm, NewtonSettings::default()),
            Err(CollocationSetupError::Resistance {
                value: r_s_ohm,
                reason: reason.to_owned()
            })
        );
    }
    let bad = NewtonSettings {
        max_step_a: f64::INFINITY,
        ..NewtonSettings::default()
    };
    assert!(matches!(
        Gl2Integrator::new(T_S, R_S, bad),
        Err(CollocationSetupError::Newton {
            field: "max_step_a",
            ..
        })
    ));
}

#[test]
fn step_is_deterministic() {
    let model = CoEnergyFlux;
    let g = integrator(T_S);
    for inputs in operating_points(&model) {
        let a = g.step(&model, &inputs, &Vector2::new(1.0, 2.0));
        let b = g.step(&model, &inputs, &Vector2::new(1.0, 2.0));
        assert_eq!(a, b);
    }
}

/// The uniqueness argument of the collocation module for the fitted grey-box model: its
/// Jacobian is a P-matrix on the Newton box (so Psi is injective there) and
/// h/2 R_s max |L^-1| < 1 for the NMPC's 1.6 ms interval (so the collocation equation is a
/// contraction in the stage flux), checked on a 1 A grid.
#[test]
fn greybox_fit_gives_a_unique_collocation_root() {
    let model = greybox();
    let limit = NewtonSettings::default().current_limit_a;
    let points = (2.0 * limit) as usize + 1;
    let report = model.check_p_matrix(limit, points);
    assert!(
        report.is_p_matrix(),
        "not a P-matrix on the box: {report:?}"
    );
    let mut lambda: f64 = 0.0;
    for a in 0..points {
        for b in 0..points {
            let i = Vector2::new(-limit + a as f64, -limit + b as f64);
            let (_, l) = model.psi_and_jacobian(&i);
            let smallest_singular = l.singular_values().min();
            lambda = lambda.max(1.0 / smallest_singular);
        }
    }
    let contraction = 0.5 * 1.6e-3 * R_S * lambda;
    assert!(
        contraction < 1.0,
        "h/2 R_s max|L^-1| = {contraction} (max|L^-1| = {lambda} A/Wb)"
    );
}

/// A flux that needs a stage current beyond the Newton box is reported, not solved.
#[test]
fn root_outside_the_box_is_reported() {
    let model = CoEnergyFlux;
    let g = integrator(T_S);
    let inputs = StepInputs {
        psi_dq_wb: model.psi_dq_wb(&Vector2::new(500.0, 0.0)),
        u_dq_v: Vector2::zeros(),
        v_dq_v: Vector2::zeros(),
        omega_el_rad_s: 0.0,
    };
    let result = g.step(&model, &inputs, &Vector2::new(380.0, 0.0));
    assert!(
        matches!(result, Err(CollocationError::OutOfRange { i_d_a, .. }) if i_d_a == 400.0),
        "got {result:?}"
    );
}
