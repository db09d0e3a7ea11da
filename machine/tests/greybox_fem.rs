//! The grey-box fit (eq. 9) on the FEM maps of `config/rsm_fem.json`: convergence,
//! optimality, error bounds, monotonicity and uniqueness of the current (eq. 3).

use std::path::Path;

use nalgebra::Vector2;
use rsm_machine::FluxModel;
use rsm_machine::fem::MachineData;
use rsm_machine::flux_model::{CurrentBox, FluxInverse, InverseSettings, current_from_flux};
use rsm_machine::greybox::fit::{cost_wb2, grid_samples};
use rsm_machine::greybox::{FitOptions, GreyBoxFit, fit_fem};

type TestResult = Result<(), Box<dyn std::error::Error>>;

fn machine() -> Result<MachineData, Box<dyn std::error::Error>> {
    Ok(MachineData::load(
        Path::new(env!("CARGO_MANIFEST_DIR")).join("../config/rsm_fem.json"),
    )?)
}

fn fitted() -> Result<(MachineData, GreyBoxFit), Box<dyn std::error::Error>> {
    let data = machine()?;
    let fit = fit_fem(&data.fem, &FitOptions::default())?;
    Ok((data, fit))
}

/// Half-width of the FEM table, A.
fn table_range_a(data: &MachineData) -> f64 {
    let f = &data.fem;
    [
        f.i_d_a[0],
        f.i_q_a[0],
        f.i_d_a[f.i_d_a.len() - 1],
        f.i_q_a[f.i_q_a.len() - 1],
    ]
    .iter()
    .fold(0.0, |m, v| v.abs().max(m))
}

#[test]
fn fit_converges_on_both_axes_and_errors_are_within_the_stated_bounds() -> TestResult {
    let (_, fit) = fitted()?;
    for (axis, f) in [("d", &fit.d), ("q", &fit.q)] {
        assert!(f.converged, "{axis}: {f:?}");
        // Scale-free first-order optimality: no relative parameter change can lower S at
        // first order by more than 1e-10 S.
        assert!(f.relative_gradient <= 1e-10, "{axis}: {f:?}");
        // Every start reaching the same optimum is evidence that it is the global one.
        assert!(
            f.starts_at_best * 2 > f.starts,
            "{axis}: only {} of {} starts at the best cost",
            f.starts_at_best,
            f.starts
        );
        assert!(
            f.theta[3] > 0.0,
            "{axis}: sigma must be normalised positive"
        );
    }
    // Stated bounds (docs and fit-flux): RMS 0.025 / 0.040 Wb, max 0.085 / 0.070 Wb.
    assert!(
        fit.d.rms_error_wb < 0.025 && fit.d.max_error_wb < 0.085,
        "{:?}",
        fit.d
    );
    assert!(
        fit.q.rms_error_wb < 0.040 && fit.q.max_error_wb < 0.070,
        "{:?}",
        fit.q
    );
    Ok(())
}

#[test]
fn perturbing_the_optimum_in_every_direction_increases_the_cost() -> TestResult {
    let (data, fit) = fitted()?;
    let (d_samples, q_samples) = grid_samples(&data.fem)?;
    for (axis, f, samples) in [("d", &fit.d, &d_samples), ("q", &fit.q, &q_samples)] {
        let best = cost_wb2(&f.theta, samples);
        assert_eq!(best, f.cost_wb2);
        for p in 0..4 {
            for relative in [1e-3, 1e-5, -1e-5, -1e-3] {
                let mut theta = f.theta;
                theta[p] *= 1.0 + relative;
                let cost = cost_wb2(&theta, samples);
                assert!(
                    cost > best,
                    "{axis}: param {p} scaled by 1{relative:+e}: {cost} <= {best}"
                );
            }
        }
        // Mixed directions: the corners of a small relative cube around the optimum.
        for corner in 0..16u32 {
            let theta: [f64; 4] = std::array::from_fn(|p| {
                let sign = if corner & (1 << p) == 0 { -1.0 } else { 1.0 };
                f.theta[p] * (1.0 + sign * 1e-4)
            });
            assert!(cost_wb2(&theta, samples) > best, "{axis}: corner {corner}");
        }
    }
    Ok(())
}

#[test]
fn monotonicity_constraint_is_inactive_on_the_fem_data() -> TestResult {
    // The bounds c0, c1, c2 >= 0 are imposed by default; the unconstrained optimum is the
    // same point, so the bounds are not active (reported by fit-flux).
    let (data, bounded) = fitted()?;
    let free = fit_fem(
        &data.fem,
        &FitOptions {
            monotone: false,
            ..FitOptions::default()
        },
    )?;
    for (b, f) in [(&bounded.d, &free.d), (&bounded.q, &free.q)] {
        assert_eq!(b.active_bounds, [false; 4], "{b:?}");
        assert!(
            (b.cost_wb2 - f.cost_wb2).abs() <= 1e-12 * f.cost_wb2,
            "{b:?} vs {f:?}"
        );
        for p in 0..4 {
            assert!(
                (b.theta[p] - f.theta[p]).abs() <= 1e-8 * f.theta[p].abs(),
                "{b:?} vs {f:?}"
            );
        }
    }
    Ok(())
}

#[test]
fn fitted_model_is_monotone_with_a_p_matrix_jacobian_on_the_table() -> TestResult {
    let (data, fit) = fitted()?;
    // Analytic: the sign conditions make L_dd, L_qq > 0 on all of R^2.
    assert_eq!(fit.flux.check_monotone_signs(), Ok(()));
    // Numerical, 401 x 401 over the table: L_dd, L_qq and det J > 0 (P-matrix, so the map
    // is injective on the square by Gale-Nikaido).
    let report = fit.flux.check_p_matrix(table_range_a(&data), 401);
    assert!(report.is_p_matrix(), "{report:?}");
    Ok(())
}

#[test]
fn fit_is_deterministic() -> TestResult {
    let (data, first) = fitted()?;
    let second = fit_fem(&data.fem, &FitOptions::default())?;
    assert_eq!(
        first.flux.theta_d.map(f64::to_bits),
        second.flux.theta_d.map(f64::to_bits)
    );
    assert_eq!(
        first.flux.theta_q.map(f64::to_bits),
        second.flux.theta_q.map(f64::to_bits)
    );
    assert_eq!(first, second);
    Ok(())
}

/// Eq. 3's algebraic equation psi = Psi(i) has exactly one solution for the fitted model:
/// the guarded Newton inverse started from very different guesses always lands on the
/// same current, the one the target was made from.
#[test]
fn algebraic_equation_has_a_unique_solution_from_any_initial_guess() -> TestResult {
    let (data, fit) = fitted()?;
    let range = table_range_a(&data);
    let bounds = CurrentBox {
        min_dq_a: Vector2::new(-range, -range),
        max_dq_a: Vector2::new(range, range),
    };
    let settings = InverseSettings::default();
    let guesses = [
        Vector2::new(0.0, 0.0),
        Vector2::new(range, range),
        Vector2::new(-range, range),
        Vector2::new(range, -range),
        Vector2::new(-range, -range),
        Vector2::new(range, 0.0),
        Vector2::new(0.0, -range),
        Vector2::new(-0.9 * range, 0.3 * range),
        Vector2::new(1e3, -1e3),
    ];
    let n = 25;
    let mut solved = 0;
    for k in 0..n {
        for j in 0..n {
            let step = 2.0 * 0.98 * range / (n - 1) as f64;
            let truth = Vector2::new(
                -0.98 * range + step * j as f64,
                -0.98 * range + step * k as f64,
            );
            let psi_target = fit.flux.psi_dq_wb(&truth);
            for guess in &guesses {
                match current_from_flux(&fit.flux, &psi_target, guess, &bounds, &settings) {
                    FluxInverse::Converged { i_dq_a, .. } => {
                        assert!(
                            (i_dq_a - truth).amax() <= 1e-9,
                            "target from {truth:?}: guess {guess:?} found another solution {i_dq_a:?}"
                        );
                        solved += 1;
                    }
                    other => panic!("target from {truth:?}, guess {guess:?}: {other:?}"),
                }
            }
        }
    }
    assert_eq!(solved, n * n * guesses.len());
    Ok(())
}
