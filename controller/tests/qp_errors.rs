//! Bad input to the active-set QP solver: clear errors at set-up, `InvalidInput` at solve.

use nalgebra::{DMatrix, DVector};
use rsm_controller::qp::{ActiveSetQp, QpError, QpSettings, QpStatus};

#[test]
fn rejects_bad_dimensions_and_settings() {
    assert!(matches!(
        ActiveSetQp::new(0, 3, QpSettings::default()),
        Err(QpError::Dimensions { n: 0, m: 3 })
    ));
    let bad = QpSettings {
        feasibility_tol: -1.0,
        ..QpSettings::default()
    };
    assert!(matches!(
        ActiveSetQp::new(2, 1, bad),
        Err(QpError::Settings {
            field: "feasibility_tol",
            ..
        })
    ));
}

#[test]
fn rejects_indefinite_and_misshaped_hessians() -> Result<(), Box<dyn std::error::Error>> {
    let mut qp = ActiveSetQp::new(2, 1, QpSettings::default())?;
    let indefinite = DMatrix::from_row_slice(2, 2, &[1.0, 2.0, 2.0, 1.0]);
    assert!(matches!(
        qp.set_hessian(&indefinite),
        Err(QpError::NotPositiveDefinite { pivot: 1, .. })
    ));
    // A failed factorisation disables solving.
    let g = DVector::from_row_slice(&[1.0, 1.0]);
    let a = DMatrix::from_row_slice(1, 2, &[1.0, 0.0]);
    let b = DVector::from_row_slice(&[1.0]);
    assert_eq!(qp.solve(&g, &a, &b, false), QpStatus::InvalidInput);
    assert!(matches!(
        qp.set_hessian(&DMatrix::identity(3, 3)),
        Err(QpError::HessianShape {
            rows: 3,
            cols: 3,
            n: 2
        })
    ));
    let nan = DMatrix::from_row_slice(2, 2, &[f64::NAN, 0.0, 0.0, 1.0]);
    assert!(qp.set_hessian(&nan).is_err());
    Ok(())
}

#[test]
fn non_finite_or_misshaped_data_is_invalid_input() -> Result<(), Box<dyn std::error::Error>> {
    let mut qp = ActiveSetQp::new(2, 1, QpSettings::default())?;
    qp.set_hessian(&DMatrix::identity(2, 2))?;
    let g = DVector::from_row_slice(&[1.0, 1.0]);
    let a = DMatrix::from_row_slice(1, 2, &[1.0, 0.0]);
    let b = DVector::from_row_slice(&[1.0]);
    assert_eq!(qp.solve(&g, &a, &b, false), QpStatus::Optimal);
    let g_nan = DVector::from_row_slice(&[f64::NAN, 1.0]);
    assert_eq!(qp.solve(&g_nan, &a, &b, false), QpStatus::InvalidInput);
    let b_inf = DVector::from_row_slice(&[f64::INFINITY]);
    assert_eq!(qp.solve(&g, &a, &b_inf, false), QpStatus::InvalidInput);
    let a_wrong = DMatrix::from_row_slice(1, 3, &[1.0, 0.0, 0.0]);
    assert_eq!(qp.solve(&g, &a_wrong, &b, false), QpStatus::InvalidInput);
    Ok(())
}

/// A zero row with a negative right-hand side is infeasible; with a non-negative one it is
/// ignored.
#[test]
fn zero_rows() -> Result<(), Box<dyn std::error::Error>> {
    let mut qp = ActiveSetQp::new(2, 2, QpSettings::default())?;
    qp.set_hessian(&DMatrix::identity(2, 2))?;
    let g = DVector::from_row_slice(&[-3.0, 0.0]);
    let a = DMatrix::from_row_slice(2, 2, &[0.0, 0.0, 1.0, 0.0]);
    let b = DVector::from_row_slice(&[0.0, 1.0]);
    assert_eq!(qp.solve(&g, &a, &b, false), QpStatus::Optimal);
    assert!((qp.x()[0] - 1.0).abs() < 1e-14 && qp.x()[1].abs() < 1e-14);
    assert!((qp.multipliers()[1] - 2.0).abs() < 1e-14);
    let b_neg = DVector::from_row_slice(&[-1.0, 1.0]);
    assert_eq!(qp.solve(&g, &a, &b_neg, false), QpStatus::Infeasible);
    Ok(())
}

#[test]
fn constraint_matrix_errors_and_prepared_solves() -> Result<(), Box<dyn std::error::Error>> {
    let mut qp = ActiveSetQp::new(2, 1, QpSettings::default())?;
    qp.set_hessian(&DMatrix::identity(2, 2))?;
    let g = DVector::from_row_slice(&[-3.0, 0.0]);
    let b = DVector::from_row_slice(&[1.0]);
    // No constraints set yet.
    assert_eq!(qp.solve_prepared(&g, &b, false), QpStatus::InvalidInput);
    assert!(matches!(
        qp.set_constraints(&DMatrix::zeros(2, 2)),
        Err(QpError::ConstraintShape {
            rows: 2,
            cols: 2,
            m: 1,
            n: 2
        })
    ));
    assert!(matches!(
        qp.set_constraints(&DMatrix::from_row_slice(1, 2, &[1.0, f64::NAN])),
        Err(QpError::NonFiniteConstraint { row: 0, col: 1 })
    ));
    assert_eq!(qp.solve_prepared(&g, &b, false), QpStatus::InvalidInput);
    let a = DMatrix::from_row_slice(1, 2, &[1.0, 0.0]);
    qp.set_constraints(&a)?;
    assert_eq!(qp.solve_prepared(&g, &b, false), QpStatus::Optimal);
    let x_prepared = qp.x().clone();
    assert_eq!(qp.solve(&g, &a, &b, false), QpStatus::Optimal);
    assert_eq!(qp.x(), &x_prepared);
    assert_eq!(x_prepared, DVector::from_row_slice(&[1.0, 0.0]));
    Ok(())
}
