//! The active-set QP solver against clarabel on random QPs of the condensed NMPC shape
//! (n = 2N, m = 7N: linearised disk + 6 hexagon facets per stage), including degenerate
//! instances (disk linearisation equal to a facet, duplicated rows, weakly active
//! constraints) and infeasible ones; plus warm-started vs cold solves.

mod qp_support;

use nalgebra::DVector;
use qp_support::{Kind, Qp, Rng, StatusClass, clarabel_solve, kkt_residual, random_qp};
use rsm_controller::qp::{ActiveSetQp, QpSettings, QpStatus};

/// Agreement required with clarabel, relative to the scale of the solution (x in V, so
/// 1e-6 relative is ~0.3 mV on a 300 V solution).
const AGREEMENT: f64 = 1e-6;

/// The independent KKT check of our own solution is much tighter than the comparison.
const KKT_TOL: f64 = 1e-9;

fn settings() -> QpSettings {
    QpSettings {
        max_iterations: 1000,
        ..QpSettings::default()
    }
}

fn class(status: QpStatus) -> StatusClass {
    match status {
        QpStatus::Optimal => StatusClass::Optimal,
        QpStatus::Infeasible => StatusClass::Infeasible,
        _ => StatusClass::Other,
    }
}

fn solver_for(qp: &Qp) -> ActiveSetQp {
    let mut s = ActiveSetQp::new(qp.n, qp.a.nrows(), settings()).expect("workspace");
    s.set_hessian(&qp.h).expect("SPD Hessian");
    s
}

fn check_against_clarabel(qp: &Qp, label: &str) -> Result<(), String> {
    let mut solver = solver_for(qp);
    let status = solver.solve(&qp.g, &qp.a, &qp.b, false);
    let (ref_class, x_ref, f_ref) = clarabel_solve(qp);
    if class(status) != ref_class {
        return Err(format!(
            "{label} ({:?}): status {status:?} but clarabel {ref_class:?}",
            qp.kind
        ));
    }
    if status != QpStatus::Optimal {
        return Ok(());
    }
    let x = solver.x();
    let scale = 1.0_f64.max(x_ref.amax());
    let dx = (x - &x_ref).amax();
    if dx > AGREEMENT * scale {
        return Err(format!(
            "{label} ({:?}): |x - x_clarabel| = {dx:e} > {:e}",
            qp.kind,
            AGREEMENT * scale
        ));
    }
    let df = (solver.objective() - f_ref).abs();
    if df > AGREEMENT * 1.0_f64.max(f_ref.abs()) {
        return Err(format!(
            "{label} ({:?}): objective {} vs clarabel {f_ref} (diff {df:e})",
            qp.kind,
            solver.objective()
        ));
    }
    let kkt = kkt_residual(qp, x, solver.multipliers());
    if kkt > KKT_TOL {
        return Err(format!(
            "{label} ({:?}): KKT residual {kkt:e} > {KKT_TOL:e}",
            qp.kind
        ));
    }
    Ok(())
}

const KINDS: [Kind; 5] = [
    Kind::Generic,
    Kind::FacetCoincident,
    Kind::Duplicated,
    Kind::WeaklyActive,
    Kind::Infeasible,
];

/// 1500 random instances over N in {1, 2, 3, 5, 10, 20} (half of them N = 2, the paper's
/// horizon) and all instance kinds.
#[test]
fn matches_clarabel_on_random_condensed_qps() {
    let mut rng = Rng::new(0x5eed_0001);
    let stage_choices = [1, 2, 2, 2, 2, 2, 3, 5, 10, 20];
    let mut failures = Vec::new();
    let mut count = [0usize; 5];
    let mut optimal = 0;
    for case in 0..1500 {
        let stages = stage_choices[rng.index(stage_choices.len())];
        let kind_index = case % KINDS.len();
        let qp = random_qp(&mut rng, stages, KINDS[kind_index]);
        count[kind_index] += 1;
        match check_against_clarabel(&qp, &format!("case {case}, N = {stages}")) {
            Ok(()) => {}
            Err(e) => failures.push(e),
        }
        if solver_for(&qp).solve(&qp.g, &qp.a, &qp.b, false) == QpStatus::Optimal {
            optimal += 1;
        }
    }
    assert!(
        failures.is_empty(),
        "{} of 1500 failed:\n{}",
        failures.len(),
        failures.join("\n")
    );
    // Sanity of the test set itself: every kind occurs, and both classes occur.
    assert!(count.iter().all(|&c| c >= 250), "kinds {count:?}");
    assert!((1000..1500).contains(&optimal), "optimal {optimal}");
}

/// The degenerate instances really are degenerate: the linearised disk coincides with a
/// facet and both are active at the optimum, yet the working set stays independent.
#[test]
fn facet_coincident_disk_is_active_and_handled() {
    let mut rng = Rng::new(0x5eed_0002);
    let mut both_active = 0;
    for _ in 0..300 {
        let qp = random_qp(&mut rng, 2, Kind::FacetCoincident);
        let mut solver = solver_for(&qp);
        assert_eq!(solver.solve(&qp.g, &qp.a, &qp.b, false), QpStatus::Optimal);
        let ax = &qp.a * solver.x();
        for k in 0..2 {
            let disk = 7 * k;
            let disk_tight = (ax[disk] - qp.b[disk]).abs() <= 1e-9 * qp.b[disk].abs();
            let facet_tight = (1..7).any(|f| {
                let i = disk + f;
                (ax[i] - qp.b[i]).abs() <= 1e-9 * qp.b[i].abs()
                    && (qp.a.row(i).transpose().normalize()
                        - qp.a.row(disk).transpose().normalize())
                    .amax()
                        < 1e-12
            });
            if disk_tight && facet_tight {
                both_active += 1;
            }
        }
        assert!(kkt_residual(&qp, solver.x(), solver.multipliers()) <= KKT_TOL);
    }
    assert!(
        both_active >= 50,
        "only {both_active} coincident active pairs"
    );
}

/// Warm-started solves give the cold solution: (a) restarting from the instance's own
/// optimal active set needs no iteration; (b) starting from a neighbouring instance's active
/// set (gradient perturbed by up to 5 % per entry) gives the same x as a cold start, in
/// fewer iterations overall.
#[test]
fn warm_start_equals_cold_start() {
    let mut rng = Rng::new(0x5eed_0003);
    let mut total_warm_iterations = 0;
    let mut total_cold_iterations = 0;
    for case in 0..600 {
        let stages = [2, 2, 5, 10, 20][case % 5];
        let kind = KINDS[case % 4]; // feasible kinds
        let qp = random_qp(&mut rng, stages, kind);
        let mut solver = solver_for(&qp);
        let cold = solver.solve(&qp.g, &qp.a, &qp.b, false);
        assert_eq!(cold, QpStatus::Optimal, "case {case}");
        let x_cold = solver.x().clone();
        let f_cold = solver.objective();
        // (a) same problem, warm from its own active set.
        assert_eq!(solver.solve(&qp.g, &qp.a, &qp.b, true), QpStatus::Optimal);
        assert_eq!(solver.iterations(), 0, "case {case}: warm restart iterated");
        let scale = 1.0_f64.max(x_cold.amax());
        assert!((solver.x() - &x_cold).amax() <= 1e-9 * scale, "case {case}");
        assert!((solver.objective() - f_cold).abs() <= 1e-9 * 1.0_f64.max(f_cold.abs()));
        // (b) perturbed gradient, warm from the previous active set vs cold.
        let pert = DVector::from_fn(qp.n, |_, _| rng.range(-0.05, 0.05));
        let g2 = qp.g.component_mul(&(pert.add_scalar(1.0)));
        let warm = solver.solve(&g2, &qp.a, &qp.b, true);
        let x_warm = solver.x().clone();
        total_warm_iterations += solver.iterations();
        let mut cold_solver = solver_for(&qp);
        let cold2 = cold_solver.solve(&g2, &qp.a, &qp.b, false);
        total_cold_iterations += cold_solver.iterations();
        assert_eq!(warm, cold2, "case {case}");
        let scale = 1.0_f64.max(cold_solver.x().amax());
        assert!(
            (x_warm - cold_solver.x()).amax() <= 1e-9 * scale,
            "case {case}: warm and cold differ"
        );
    }
    assert!(
        total_warm_iterations < total_cold_iterations,
        "warm {total_warm_iterations} vs cold {total_cold_iterations}"
    );
}

/// The iteration cap is honoured and reported.
#[test]
fn iteration_cap_is_reported() {
    let mut rng = Rng::new(0x5eed_0004);
    let mut capped = 0;
    for _ in 0..100 {
        let qp = random_qp(&mut rng, 10, Kind::Generic);
        let mut solver = ActiveSetQp::new(
            qp.n,
            qp.a.nrows(),
            QpSettings {
                max_iterations: 2,
                ..QpSettings::default()
            },
        )
        .expect("workspace");
        solver.set_hessian(&qp.h).expect("SPD");
        let status = solver.solve(&qp.g, &qp.a, &qp.b, false);
        assert!(solver.iterations() <= 2);
        let mut full = solver_for(&qp);
        let full_status = full.solve(&qp.g, &qp.a, &qp.b, false);
        if full.iterations() > 2 {
            assert_eq!(status, QpStatus::IterationLimit);
            capped += 1;
        } else {
            assert_eq!(status, full_status);
        }
    }
    assert!(
        capped > 10,
        "only {capped} instances needed more than 2 iterations"
    );
}
