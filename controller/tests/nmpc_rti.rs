//! The RTI solver of eq. 14: the LQR terminal weight, convergence of repeated RTI steps on a
//! fixed problem to a KKT point of eq. 14 (verified independently), the constraints in
//! closed loop, N = 2, 10, 20, and the failure paths.

mod nmpc_support;
mod qp_support;

use nalgebra::{DMatrix, DVector, Matrix2, Vector2};
use nmpc_support::{
    ModelPlant, R_S_OHM, U_DC_V, greybox, params, psi_low, refs_58, refs_at, settings,
    settings_with_newton_tolerance,
};
use qp_support::{StatusClass, clarabel_scaled};
use rsm_config::NmpcConfig;
use rsm_controller::collocation::{Gl2Integrator, NewtonSettings, StepInputs};
use rsm_controller::nmpc::riccati::{lqr_gain, riccati_step};
use rsm_controller::nmpc::{
    NmpcError, NmpcParams, NmpcReferences, NmpcSettings, RtiSolver, RtiStatus, TerminalWeight,
};
use rsm_controller::qp::QpSettings;
use rsm_inverter::{disk_radius_v, is_in_safety_hexagon_dq, project_onto_disk, safety_hexagon_dq};
use rsm_machine::greybox::GreyBoxFlux;

/// The model linearised at the origin with one GL2 step of `dt` (independent of the solver).
fn origin_model(dt: f64) -> (Matrix2<f64>, Matrix2<f64>) {
    let integ = Gl2Integrator::new(dt, R_S_OHM, NewtonSettings::default()).expect("integrator");
    let inputs = StepInputs {
        psi_dq_wb: Vector2::zeros(),
        u_dq_v: Vector2::zeros(),
        v_dq_v: Vector2::zeros(),
        omega_el_rad_s: 0.0,
    };
    let s = integ
        .step(&greybox(), &inputs, &Vector2::zeros())
        .expect("origin step");
    (s.d_psi_next_d_psi, s.d_psi_next_d_u)
}

/// W_N solves the DARE, is the infinite-horizon LQR cost (checked by simulating the closed
/// loop), and compares with the authors' W_N = 87 (acados scaling, authors-simulation §4.4).
#[test]
fn lqr_terminal_weight_is_the_lqr_cost_to_go() -> Result<(), Box<dyn std::error::Error>> {
    for n in [2, 10, 20] {
        let s = settings(n, 250e-6);
        let rti = RtiSolver::new(&s, greybox(), R_S_OHM)?;
        let p = rti.terminal_weight();
        let dt = s.interval_s();
        let (a, b) = origin_model(dt);
        let q = Matrix2::identity() * (dt * s.stage_weight_flux());
        let r = Matrix2::identity() * (dt * s.stage_weight_voltage());
        let next = riccati_step(&a, &b, &q, &r, &p).expect("step");
        assert!(
            (next - p).amax() <= 1e-12 * p.amax(),
            "N = {n}: DARE residual"
        );
        assert_eq!(p, p.transpose());
        assert!(p.symmetric_eigenvalues().min() >= q[(0, 0)]);
        // Closed loop u = -K x: the summed stage cost from x0 equals 1/2 x0' P x0.
        let k = lqr_gain(&a, &b, &r, &p).expect("gain");
        for x0 in [Vector2::new(0.1, 0.0), Vector2::new(-0.03, 0.07)] {
            let mut x = x0;
            let mut cost = 0.0;
            for _ in 0..200_000 {
                let u = -(k * x);
                cost += 0.5 * (x.dot(&(q * x)) + u.dot(&(r * u)));
                x = a * x + b * u;
            }
            let predicted = 0.5 * x0.dot(&(p * x0));
            assert!(
                (cost - predicted).abs() <= 1e-9 * predicted,
                "N = {n}: cost {cost} vs 1/2 x'Px {predicted}"
            );
        }
        eprintln!(
            "N = {n}: W_N = diag({:.6}, {:.6}) 1/Wb^2 (DARE with dt q, dt r); \
             W_N / dt = ({:.3}, {:.3}); W_N / (4 dt) = ({:.3}, {:.3})",
            p[(0, 0)],
            p[(1, 1)],
            p[(0, 0)] / dt,
            p[(1, 1)] / dt,
            p[(0, 0)] / (4.0 * dt),
            p[(1, 1)] / (4.0 * dt)
        );
        if n == 2 {
            // The authors' code has W_N = 87 = DARE(A, B, 312.5 I, 1e-4 I) / 4 (86.85,
            // authors-simulation §4.4): the same Riccati solution in another scaling.
            let authors = p / (4.0 * dt);
            assert!((authors[(0, 0)] - 86.85).abs() < 0.01 * 86.85, "{authors}");
        }
    }
    Ok(())
}

/// The single-shooting objective of eq. 14 from `psi0` for the controls `u` (flat), with an
/// independent GL2 integrator.
fn single_shooting(
    rti: &RtiSolver,
    psi0: &Vector2<f64>,
    u: &DVector<f64>,
    p: &NmpcParams,
    refs: &NmpcReferences,
) -> (f64, Vec<Vector2<f64>>) {
    let n = rti.settings().shooting_intervals();
    let integ = Gl2Integrator::new(
        rti.settings().interval_s(),
        R_S_OHM,
        NewtonSettings {
            tolerance_wb: 1e-14,
            ..NewtonSettings::default()
        },
    )
    .expect("integrator");
    let flux = greybox();
    let mut psi = vec![*psi0];
    let mut warm = Vector2::zeros();
    let controls: Vec<Vector2<f64>> = (0..n)
        .map(|k| Vector2::new(u[2 * k], u[2 * k + 1]))
        .collect();
    for uk in &controls {
        let inputs = StepInputs {
            psi_dq_wb: *psi.last().expect("node"),
            u_dq_v: *uk,
            v_dq_v: p.v_dq_v,
            omega_el_rad_s: p.omega_el_rad_s,
        };
        let s = integ.step(&flux, &inputs, &warm).expect("step");
        warm = s.i_stage_dq_a;
        psi.push(s.psi_next_dq_wb);
    }
    let f = rti
        .weights()
        .objective(&psi, &controls, &refs.psi_ref_dq_wb, &refs.u_ref_dq_v);
    (f, psi)
}

/// Repeated RTI steps (feedback + prepare, no shift) with the same state estimate converge;
/// the limit is verified to be a KKT point of eq. 14 independently of the solver:
/// the dynamics by an independent integration, the nonlinear disk and the hexagon directly,
/// clarabel's solution of the converged QP is a zero step, and the Lagrangian gradient built
/// from the finite-difference gradient of the single-shooting objective and the QP's
/// multipliers vanishes.
#[test]
fn rti_converges_to_a_kkt_point_of_eq14() -> Result<(), Box<dyn std::error::Error>> {
    for n in [2, 10, 20] {
        let s = settings_with_newton_tolerance(n, 0.0, 1e-14);
        let mut rti = RtiSolver::new(&s, greybox(), R_S_OHM)?;
        let (p, refs, psi0) = (params(), refs_58(), psi_low());
        rti.reset(&psi0, &Vector2::zeros(), &p);
        let mut previous = Vector2::zeros();
        let mut step = f64::INFINITY;
        for _ in 0..80 {
            let out = rti.feedback(&psi0, &p, &refs);
            assert_eq!(out.status, RtiStatus::Solved, "N = {n}");
            step = (out.u_dq_v - previous).amax();
            previous = out.u_dq_v;
            rti.prepare();
        }
        assert!(
            step <= 1e-8,
            "N = {n}: not converged, last change {step:e} V"
        );
        // One more feedback at the converged linearisation gives the QP to examine.
        let out = rti.feedback(&psi0, &p, &refs);
        assert_eq!(out.status, RtiStatus::Solved);
        let u: Vec<Vector2<f64>> = rti.u_trajectory().to_vec();
        let u_flat = DVector::from_fn(2 * n, |i, _| u[i / 2][i % 2]);
        // Dynamics.
        let (_, psi_sim) = single_shooting(&rti, &psi0, &u_flat, &p, &refs);
        for (k, (a, b)) in psi_sim.iter().zip(rti.psi_trajectory()).enumerate() {
            assert!(
                (a - b).amax() <= 1e-10,
                "N = {n}: node {k} off the dynamics"
            );
        }
        // Nonlinear disk and hexagon on every stage.
        let radius = disk_radius_v(U_DC_V);
        let (c_hex, c_off) = safety_hexagon_dq(U_DC_V);
        let mut disk_active = 0;
        for (k, uk) in u.iter().enumerate() {
            assert!(
                uk.norm_squared() <= radius * radius * (1.0 + 1e-9),
                "N = {n}: disk at {k}"
            );
            if uk.norm_squared() >= radius * radius * (1.0 - 1e-9) {
                disk_active += 1;
            }
            let viol = (c_hex * uk - c_off).max();
            assert!(viol <= 1e-7, "N = {n}: hexagon at {k}: {viol:e}");
        }
        assert!(is_in_safety_hexagon_dq(&u[0], U_DC_V));
        assert!(
            disk_active >= 1,
            "N = {n}: the test point should saturate the voltage"
        );
        // clarabel on the converged QP: a zero step.
        let (h, g, a, b) = rti.condensed_qp();
        let empty = DMatrix::zeros(0, 2 * n);
        let (class, w) = clarabel_scaled(h, g, (&empty, &DVector::zeros(0)), (a, b));
        assert_eq!(class, StatusClass::Optimal);
        assert!(w.amax() <= 1e-6, "N = {n}: clarabel step {:e} V", w.amax());
        // Lagrangian stationarity with the finite-difference objective gradient.
        let lambda = rti.qp().multipliers().clone();
        let delta = 1e-3;
        let mut grad = DVector::zeros(2 * n);
        for i in 0..2 * n {
            let mut up = u_flat.clone();
            up[i] += delta;
            let mut dn = u_flat.clone();
            dn[i] -= delta;
            grad[i] = (single_shooting(&rti, &psi0, &up, &p, &refs).0
                - single_shooting(&rti, &psi0, &dn, &p, &refs).0)
                / (2.0 * delta);
        }
        // Constraint gradients in u (not in the increment): disk 2 u_k, hexagon C.
        let mut lagrangian = grad.clone();
        for k in 0..n {
            let mu = lambda[7 * k];
            assert!(mu >= 0.0);
            assert!(
                (mu * (radius * radius - u[k].norm_squared())).abs()
                    <= 1e-9 * mu.max(1e-12) * radius * radius
            );
            lagrangian[2 * k] += mu * 2.0 * u[k].x;
            lagrangian[2 * k + 1] += mu * 2.0 * u[k].y;
            for f in 0..6 {
                let nu = lambda[7 * k + 1 + f];
                assert!(nu >= 0.0);
                lagrangian[2 * k] += nu * c_hex[(f, 0)];
                lagrangian[2 * k + 1] += nu * c_hex[(f, 1)];
            }
        }
        let rel = lagrangian.amax() / grad.amax();
        assert!(
            rel <= 1e-6,
            "N = {n}: Lagrangian gradient {rel:e} of the objective gradient"
        );
        eprintln!(
            "N = {n}: converged u0 = ({:.4}, {:.4}) V, |u0| = {:.4} V (disk {:.4} V), \
             {disk_active} stages on the disk, |grad L| / |grad f| = {rel:.1e}",
            u[0].x,
            u[0].y,
            u[0].norm(),
            radius
        );
    }
    Ok(())
}

/// Closed loop with the model as plant (one-period actuation delay, eq. 11): every output
/// lies in the safety hexagon exactly, satisfies the disk linearised at the iterate (so its
/// excursion is at most |u_0 - u_bar_0|^2), and the flux reaches the reference.
#[test]
fn closed_loop_respects_hexagon_and_linearised_disk() -> Result<(), Box<dyn std::error::Error>> {
    for n in [2, 10, 20] {
        let ts = 250e-6;
        let mut rti = RtiSolver::new(&settings(n, ts), greybox(), R_S_OHM)?;
        let (p, refs) = (params(), refs_58());
        let mut plant = ModelPlant::new(psi_low(), ts, 5);
        let radius = disk_radius_v(U_DC_V);
        let mut applied = Vector2::zeros();
        let mut excursions = 0;
        let mut max_excursion: f64 = 0.0;
        for _ in 0..400 {
            let u_bar0 = rti.u_trajectory()[0];
            let out = rti.feedback(&plant.psi, &p, &refs);
            assert_eq!(out.status, RtiStatus::Solved, "N = {n}");
            assert!(is_in_safety_hexagon_dq(&out.u_dq_v, U_DC_V), "N = {n}");
            let du = out.u_dq_v - u_bar0;
            let excess = out.u_dq_v.norm_squared() - radius * radius;
            assert!(
                excess <= du.norm_squared() + 1e-9 * radius * radius,
                "N = {n}: linearised disk violated"
            );
            if excess > 0.0 {
                excursions += 1;
                max_excursion = max_excursion.max(out.u_dq_v.norm() - radius);
            }
            plant.step(&applied, &p);
            applied = out.u_dq_v;
            rti.prepare();
        }
        let err = (plant.psi - refs.psi_ref_dq_wb).norm() / refs.psi_ref_dq_wb.norm();
        eprintln!(
            "N = {n}: final flux error {:.2e} (relative), disk excursions {excursions}/400, \
             max {max_excursion:.3} V",
            err
        );
        assert!(err < 1e-2, "N = {n}: flux error {err}");
    }
    Ok(())
}

/// On a QP failure the output is the previous voltage projected onto the disk, flagged;
/// non-finite input is rejected the same way.
#[test]
fn failures_give_the_safe_output() -> Result<(), Box<dyn std::error::Error>> {
    let s = settings(10, 250e-6)
        .to_builder()
        .qp(QpSettings {
            max_iterations: 1,
            ..QpSettings::default()
        })
        .build()?;
    let mut rti = RtiSolver::new(&s, greybox(), R_S_OHM)?;
    let (p, refs) = (params(), refs_58());
    // A large previous voltage (outside the disk), then a transient needing many iterations.
    let big = Vector2::new(300.0, 250.0);
    rti.reset(&psi_low(), &big, &p);
    let out = rti.feedback(&psi_low(), &p, &refs);
    assert_eq!(out.status, RtiStatus::QpIterationLimit);
    let (expected, outside) = project_onto_disk(&big, U_DC_V);
    assert!(outside);
    assert_eq!(out.u_dq_v, expected);
    assert_eq!(rti.last_output(), expected);
    let nan = Vector2::new(f64::NAN, 0.0);
    let out = rti.feedback(&nan, &p, &refs);
    assert_eq!(out.status, RtiStatus::InvalidInput);
    assert_eq!(out.u_dq_v, expected);
    let low_dc = NmpcParams { u_dc_v: 100.0, ..p };
    let out = rti.feedback(&Vector2::new(f64::INFINITY, 0.0), &low_dc, &refs);
    assert_eq!(out.status, RtiStatus::InvalidInput);
    assert_eq!(out.u_dq_v, project_onto_disk(&expected, 100.0).0);
    Ok(())
}

/// A collapsing DC link: the constraint sets shrink with the measured u_dc every cycle.
#[test]
fn constraints_follow_the_measured_dc_link() -> Result<(), Box<dyn std::error::Error>> {
    let ts = 250e-6;
    let mut rti = RtiSolver::new(&settings(2, ts), greybox(), R_S_OHM)?;
    let refs = refs_58();
    let mut plant = ModelPlant::new(psi_low(), ts, 5);
    for k in 0..200 {
        let u_dc = U_DC_V * (1.0 - 0.004 * k as f64).max(0.05);
        let p = NmpcParams {
            u_dc_v: u_dc,
            ..params()
        };
        let out = rti.feedback(&plant.psi, &p, &refs);
        assert_eq!(out.status, RtiStatus::Solved, "cycle {k}");
        assert!(is_in_safety_hexagon_dq(&out.u_dq_v, u_dc), "cycle {k}");
        plant.step(&out.u_dq_v, &p);
        rti.prepare();
    }
    Ok(())
}

/// Settings outside the configuration's ranges cannot be built (the key and the
/// configuration's reason in the error); invalid models are the solver's errors.
#[test]
fn invalid_settings_and_models_are_errors() {
    let model = greybox();
    let max_n = NmpcConfig::SHOOTING_INTERVALS.max as usize;
    let cases = [
        (
            NmpcSettings::builder().shooting_intervals(0),
            "shooting_intervals",
            NmpcConfig::SHOOTING_INTERVALS.check_usize(0).err(),
        ),
        (
            NmpcSettings::builder().shooting_intervals(max_n + 1),
            "shooting_intervals",
            NmpcConfig::SHOOTING_INTERVALS.check_usize(max_n + 1).err(),
        ),
        (
            NmpcSettings::builder().horizon_s(-1.0),
            "horizon_s",
            NmpcConfig::HORIZON_S.check(-1.0).err(),
        ),
        (
            NmpcSettings::builder().horizon_s(f64::NAN),
            "horizon_s",
            NmpcConfig::HORIZON_S.check(f64::NAN).err(),
        ),
        (
            NmpcSettings::builder().terminal(TerminalWeight::Explicit(f64::NAN)),
            "terminal_weight_flux",
            NmpcConfig::TERMINAL_WEIGHT_FLUX.check(f64::NAN).err(),
        ),
    ];
    for (builder, key, expected) in cases {
        match builder.build() {
            Err(NmpcError::Setting { field, reason, .. }) => {
                assert_eq!(field, key);
                assert_eq!(Some(reason), expected, "{key}");
            }
            other => panic!("{key}: {other:?}"),
        }
    }
    assert!(matches!(
        RtiSolver::new(&NmpcSettings::default(), model, -0.4),
        Err(NmpcError::Integrator(_))
    ));
    let broken = GreyBoxFlux {
        theta_d: [f64::NAN; 4],
        theta_q: model.theta_q,
    };
    assert!(RtiSolver::new(&NmpcSettings::default(), broken, R_S_OHM).is_err());
    // An explicit terminal weight is used as given.
    let s = NmpcSettings::builder()
        .terminal(TerminalWeight::Explicit(87.0))
        .build()
        .expect("explicit W_N in range");
    let rti = RtiSolver::new(&s, model, R_S_OHM).expect("explicit W_N");
    assert_eq!(rti.terminal_weight(), Matrix2::identity() * 87.0);
}

/// A feedback consumes its preparation: a second one without `prepare` is refused (the
/// linearisation belongs to the previous iterate), and `prepare` restores operation.
#[test]
fn feedback_requires_a_fresh_preparation() -> Result<(), Box<dyn std::error::Error>> {
    let mut rti = RtiSolver::new(&settings(2, 250e-6), greybox(), R_S_OHM)?;
    let (p, refs) = (params(), refs_58());
    let first = rti.feedback(&psi_low(), &p, &refs);
    assert_eq!(first.status, RtiStatus::Solved);
    let second = rti.feedback(&psi_low(), &p, &refs);
    assert_eq!(second.status, RtiStatus::NotPrepared);
    assert_eq!(second.u_dq_v, project_onto_disk(&first.u_dq_v, U_DC_V).0);
    assert!(matches!(
        rti.prepare(),
        rsm_controller::nmpc::PrepareStatus::Ready
    ));
    assert_eq!(
        rti.feedback(&psi_low(), &p, &refs).status,
        RtiStatus::Solved
    );
    Ok(())
}

/// Speed and disturbance changes between the linearisation and the feedback enter to first
/// order (defects corrected by `B dv + d psi/d omega d omega`): from a converged iterate at
/// a consistent steady state (zero adjoint), the feedback with changed parameters differs
/// from one linearised with the changed parameters by an error that shrinks quadratically
/// (without the correction it would shrink linearly: the QP would not see the change). At
/// a constrained optimum the adjoint is not zero and `B(p)' l` vs `B(p')' l` makes the
/// difference first order: the insertion is exact only in the defects.
#[test]
fn parameter_changes_enter_the_feedback_to_first_order() -> Result<(), Box<dyn std::error::Error>> {
    let s = settings_with_newton_tolerance(10, 0.0, 1e-14);
    let i_ss = Vector2::new(10.0, 20.0);
    let refs = refs_at(&i_ss);
    let p = params();
    let psi0 = refs.psi_ref_dq_wb;
    let mut converged = RtiSolver::new(&s, greybox(), R_S_OHM)?;
    converged.reset(&psi0, &refs.u_ref_dq_v, &p);
    for _ in 0..5 {
        assert!(converged.feedback(&psi0, &p, &refs).status.is_solved());
        converged.prepare();
    }
    assert!(converged.feedback(&psi0, &p, &refs).status.is_solved());
    let error = |scale: f64| -> (f64, f64) {
        let changed = NmpcParams {
            omega_el_rad_s: p.omega_el_rad_s + 20.0 * scale,
            v_dq_v: p.v_dq_v + Vector2::new(15.0, -10.0) * scale,
            u_dc_v: p.u_dc_v,
        };
        let mut first_order = converged.clone();
        first_order.prepare_with(&p);
        let a = first_order.feedback(&psi0, &changed, &refs);
        let mut exact = converged.clone();
        exact.prepare_with(&changed);
        let b = exact.feedback(&psi0, &changed, &refs);
        assert!(a.status.is_solved() && b.status.is_solved());
        assert!(exact.qp().active_set().is_empty());
        (
            (a.u_dq_v - b.u_dq_v).amax(),
            (b.u_dq_v - refs.u_ref_dq_v).amax(),
        )
    };
    let (e1, step1) = error(1.0);
    let (e2, _) = error(0.5);
    let (e4, _) = error(0.25);
    assert!(
        step1 > 1.0,
        "the parameter change should move the output ({step1} V)"
    );
    for (big, small) in [(e1, e2), (e2, e4)] {
        let ratio = big / small;
        assert!(
            ratio > 3.5,
            "error ratio {ratio} (errors {e1:e}, {e2:e}, {e4:e} V)"
        );
    }
    assert!(
        e1 < 1e-2 * step1,
        "first-order error {e1:e} V vs step {step1} V"
    );
    Ok(())
}
