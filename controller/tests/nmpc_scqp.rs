//! The SCQP pieces against finite differences: the disk's linearisation and its
//! multiplier-weighted curvature, the RTI's condensed gradient and Gauss-Newton Hessian
//! against the finite-difference gradient and Jacobian of the single-shooting problem, and
//! the `2 mu I` term in the RTI's Hessian.

mod nmpc_support;

use nalgebra::{DMatrix, DVector, Vector2};
use nmpc_support::{
    OMEGA_EL_RAD_S, R_S_OHM, greybox, j, params, refs_58, settings, settings_with_newton_tolerance,
};
use rsm_controller::collocation::{Gl2Integrator, NewtonSettings, StepInputs};
use rsm_controller::nmpc::condensing::{Condenser, StageCosts};
use rsm_controller::nmpc::ocp::{disk_curvature, disk_gradient, disk_offset, disk_value};
use rsm_controller::nmpc::{NmpcReferences, RtiSolver, RtiStatus};
use rsm_machine::FluxModel;

#[test]
fn disk_linearisation_and_curvature_match_finite_differences() {
    let delta = 1e-4;
    for (ux, uy, mu) in [(100.0, 250.0, 3e-8), (-321.0, 5.0, 0.0), (0.0, 0.0, 1.0)] {
        let u = Vector2::new(ux, uy);
        let grad = disk_gradient(&u);
        for axis in 0..2 {
            let mut e = Vector2::zeros();
            e[axis] = delta;
            let fd = (disk_value(&(u + e)) - disk_value(&(u - e))) / (2.0 * delta);
            assert!((fd - grad[axis]).abs() <= 1e-6 * (1.0 + grad.amax()));
            // Curvature: FD of mu * grad h.
            let fd_hess = (disk_gradient(&(u + e)) - disk_gradient(&(u - e))) * mu / (2.0 * delta);
            let mut expected = Vector2::zeros();
            expected[axis] = disk_curvature(mu);
            assert!((fd_hess - expected).amax() <= 1e-9 * (1.0 + mu));
        }
        // The linearised disk is h(u) + grad' du <= rho^2, with remainder |du|^2.
        let rho = 321.0;
        let du = Vector2::new(7.0, -3.0);
        let lin = rho * rho - disk_offset(&u, rho) + grad.dot(&du);
        assert!((disk_value(&(u + du)) - lin - du.norm_squared()).abs() <= 1e-9 * rho * rho);
    }
    assert_eq!(disk_curvature(-1.0), 0.0);
}

/// Controls (flat) -> simulated flux nodes from `psi0` with an independent integrator.
fn simulate(dt: f64, psi0: &Vector2<f64>, u: &DVector<f64>) -> Vec<Vector2<f64>> {
    let integ = Gl2Integrator::new(
        dt,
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
    for k in 0..u.len() / 2 {
        let inputs = StepInputs {
            psi_dq_wb: psi[k],
            u_dq_v: Vector2::new(u[2 * k], u[2 * k + 1]),
            v_dq_v: Vector2::zeros(),
            omega_el_rad_s: OMEGA_EL_RAD_S,
        };
        let s = integ.step(&flux, &inputs, &warm).expect("step");
        warm = s.i_stage_dq_a;
        psi.push(s.psi_next_dq_wb);
    }
    psi
}

/// At a consistent trajectory (a steady state, zero defects) and the state estimate on it,
/// the RTI's condensed gradient is the gradient of the single-shooting objective, and its
/// Hessian (mu = 0) is the Gauss-Newton matrix J'QJ + R with J the finite-difference
/// Jacobian of the simulated fluxes.
#[test]
fn condensed_gradient_and_gauss_newton_hessian_match_finite_differences()
-> Result<(), Box<dyn std::error::Error>> {
    for n in [2, 5, 10] {
        let s = settings_with_newton_tolerance(n, 0.0, 1e-14);
        let dt = s.interval_s();
        let mut rti = RtiSolver::new(&s, greybox(), R_S_OHM)?;
        // Steady state at i = (10, 20) A: u = R i + omega J psi(i).
        let i_ss = Vector2::new(10.0, 20.0);
        let psi_ss = greybox().psi_dq_wb(&i_ss);
        let u_ss = i_ss * R_S_OHM + j() * psi_ss * OMEGA_EL_RAD_S;
        let p = params();
        rti.reset(&psi_ss, &u_ss, &p);
        let defect = rti
            .linearisation()
            .iter()
            .map(|l| l.c.amax())
            .fold(0.0, f64::max);
        assert!(defect <= 1e-12, "steady state defect {defect:e}");
        let refs = NmpcReferences {
            psi_ref_dq_wb: refs_58().psi_ref_dq_wb,
            u_ref_dq_v: u_ss + Vector2::new(30.0, -20.0),
        };
        let out = rti.feedback(&psi_ss, &p, &refs);
        assert_eq!(out.status, RtiStatus::Solved);
        let (h, g, _, _) = rti.condensed_qp();
        let u0 = DVector::from_fn(2 * n, |i, _| u_ss[i % 2]);
        let w = rti.weights();
        let objective = |u: &DVector<f64>| {
            let psi = simulate(dt, &psi_ss, u);
            let controls: Vec<_> = (0..n)
                .map(|k| Vector2::new(u[2 * k], u[2 * k + 1]))
                .collect();
            w.objective(&psi, &controls, &refs.psi_ref_dq_wb, &refs.u_ref_dq_v)
        };
        let delta = 1e-2;
        let mut jac = DMatrix::zeros(2 * n, 2 * n);
        for i in 0..2 * n {
            let mut up = u0.clone();
            up[i] += delta;
            let mut dn = u0.clone();
            dn[i] -= delta;
            let fd = (objective(&up) - objective(&dn)) / (2.0 * delta);
            assert!(
                (fd - g[i]).abs() <= 1e-6 * g.amax(),
                "N = {n}: gradient {i}: FD {fd:e} vs condensed {:e}",
                g[i]
            );
            let (pu, pd) = (simulate(dt, &psi_ss, &up), simulate(dt, &psi_ss, &dn));
            for k in 1..=n {
                for r in 0..2 {
                    jac[(2 * (k - 1) + r, i)] = (pu[k][r] - pd[k][r]) / (2.0 * delta);
                }
            }
        }
        let mut qbar = DMatrix::zeros(2 * n, 2 * n);
        for k in 0..n {
            let qk = if k + 1 == n {
                w.terminal
            } else {
                nalgebra::Matrix2::identity() * w.flux
            };
            qbar.view_mut((2 * k, 2 * k), (2, 2)).copy_from(&qk);
        }
        let gn = jac.transpose() * qbar * &jac + DMatrix::identity(2 * n, 2 * n) * w.voltage;
        let err = (h - &gn).amax();
        assert!(err <= 1e-6 * gn.amax(), "N = {n}: GN Hessian error {err:e}");
    }
    Ok(())
}

/// After a feedback with the disk active, the next preparation's Hessian is the
/// Gauss-Newton Hessian of the new linearisation plus 2 mu_k I on the diagonal blocks.
#[test]
fn prepared_hessian_contains_the_disk_curvature() -> Result<(), Box<dyn std::error::Error>> {
    let n = 10;
    let mut rti = RtiSolver::new(&settings(n, 250e-6), greybox(), R_S_OHM)?;
    let (p, refs) = (params(), refs_58());
    let psi0 = nmpc_support::psi_low();
    rti.reset(&psi0, &Vector2::zeros(), &p);
    let mut positive = false;
    for _ in 0..5 {
        assert_eq!(rti.feedback(&psi0, &p, &refs).status, RtiStatus::Solved);
        rti.prepare();
        let mu = rti.disk_multipliers().to_vec();
        positive |= mu.iter().any(|&m| m > 0.0);
        let w = *rti.weights();
        let costs = StageCosts {
            flux_weight: w.flux,
            terminal: &w.terminal,
        };
        let mut gn = DMatrix::zeros(2 * n, 2 * n);
        assert!(Condenser::new(n).hessian(
            rti.linearisation(),
            &costs,
            &vec![w.voltage; n],
            &mut gn
        ));
        let (h, _, _, _) = rti.condensed_qp();
        let diff = h - gn;
        for r in 0..2 * n {
            for c in 0..2 * n {
                let expected = if r == c {
                    disk_curvature(mu[r / 2])
                } else {
                    0.0
                };
                assert!(
                    (diff[(r, c)] - expected).abs() <= 1e-12 * h.amax(),
                    "({r}, {c}): {} vs {expected}",
                    diff[(r, c)]
                );
            }
        }
    }
    assert!(positive, "the disk never became active");
    Ok(())
}
