//! The voltage-limited speed of an operating point (paper eqs. 19-20).
//!
//! In steady state (d psi/dt = 0, v = 0) eq. 1 gives u = R_s i + omega J psi. The largest
//! electrical speed at which this voltage stays in the disk of the inverter,
//! |u| <= u_dc / sqrt(3) (eq. 19), is the larger root of the quadratic (eq. 20)
//! |R_s i + omega J psi|^2 - (u_dc / sqrt(3))^2 = 0, and omega_m* = omega / n_p.

use nalgebra::Vector2;

/// The speed limit of one operating point.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SpeedLimit {
    /// Electrical angular speed omega in rad/s.
    pub omega_el_rad_s: f64,
    /// Mechanical angular speed omega_m* = omega / n_p in rad/s.
    pub omega_m_rad_s: f64,
}

/// Why eq. 20 has no usable root.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum SpeedLimitError {
    /// A non-finite value, u_dc <= 0, R_s < 0 or n_p <= 0.
    #[error("invalid speed-limit input: {what}")]
    InvalidInput {
        /// Which input.
        what: &'static str,
    },
    /// psi = 0: the voltage does not grow with speed, no limit.
    #[error("zero flux: the voltage does not depend on the speed")]
    ZeroFlux,
    /// |R_s i| alone exceeds u_dc/sqrt(3): infeasible at any speed.
    #[error("resistive voltage {resistive_v} V exceeds the limit {limit_v} V at standstill")]
    Infeasible {
        /// |R_s i| in V.
        resistive_v: f64,
        /// u_dc/sqrt(3) in V.
        limit_v: f64,
    },
}

/// omega_el and omega_m* of eqs. 19-20 for the reference current `i_ref_dq_a` (A) and flux
/// `psi_ref_dq_wb` (Wb), DC-link voltage `u_dc_v`, stator resistance and pole pairs.
///
/// With a = R_s i, b = J psi and rho = u_dc/sqrt(3): omega^2 |b|^2 + 2 omega a.b + |a|^2 -
/// rho^2 = 0, larger root omega = (-a.b + sqrt(D)) / |b|^2, D = (a.b)^2 - |b|^2 (|a|^2 - rho^2),
/// evaluated as (rho^2 - |a|^2) / (a.b + sqrt(D)) when a.b > 0 (no cancellation).
pub fn speed_limit(
    i_ref_dq_a: &Vector2<f64>,
    psi_ref_dq_wb: &Vector2<f64>,
    u_dc_v: f64,
    stator_resistance_ohm: f64,
    pole_pairs: f64,
) -> Result<SpeedLimit, SpeedLimitError> {
    let finite = |v: &Vector2<f64>| v.x.is_finite() && v.y.is_finite();
    if !finite(i_ref_dq_a) {
        return Err(SpeedLimitError::InvalidInput { what: "current" });
    }
    if !finite(psi_ref_dq_wb) {
        return Err(SpeedLimitError::InvalidInput { what: "flux" });
    }
    if !(u_dc_v.is_finite() && u_dc_v > 0.0) {
        return Err(SpeedLimitError::InvalidInput { what: "u_dc" });
    }
    if !(stator_resistance_ohm.is_finite() && stator_resistance_ohm >= 0.0) {
        return Err(SpeedLimitError::InvalidInput {
            what: "stator resistance",
        });
    }
    if !(pole_pairs.is_finite() && pole_pairs > 0.0) {
        return Err(SpeedLimitError::InvalidInput { what: "pole pairs" });
    }
    let a = i_ref_dq_a * stator_resistance_ohm;
    // J psi with J = [0 -1; 1 0].
    let b = Vector2::new(-psi_ref_dq_wb.y, psi_ref_dq_wb.x);
    let rho2 = u_dc_v * u_dc_v / 3.0;
    let (ab, a2, b2) = (a.dot(&b), a.norm_squared(), b.norm_squared());
    if b2 == 0.0 {
        return Err(SpeedLimitError::ZeroFlux);
    }
    if a2 > rho2 {
        return Err(SpeedLimitError::Infeasible {
            resistive_v: a2.sqrt(),
            limit_v: rho2.sqrt(),
        });
    }
    let root = (ab * ab - b2 * (a2 - rho2)).sqrt();
    let omega_el_rad_s = if ab > 0.0 {
        (rho2 - a2) / (ab + root)
    } else {
        (root - ab) / b2
    };
    Ok(SpeedLimit {
        omega_el_rad_s,
        omega_m_rad_s: omega_el_rad_s / pole_pairs,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    const I_REF_A: Vector2<f64> = Vector2::new(16.45, 31.99);
    const PSI_REF_WB: Vector2<f64> = Vector2::new(0.819, 0.417);

    /// The paper's inputs as printed give 169.34 rad/s: the printed psi_ref is rounded
    /// to 1 mWb, which moves the result by 0.02 rad/s. The paper's 169.32 (and 169.92 with
    /// R_s = 0.4) come from the unrounded FEM flux, see tests/speed_limit.rs.
    #[test]
    fn paper_inputs_as_printed() -> Result<(), SpeedLimitError> {
        let limit = speed_limit(&I_REF_A, &PSI_REF_WB, 556.0, 0.45, 2.0)?;
        assert!((169.34..169.35).contains(&limit.omega_m_rad_s), "{limit:?}");
        assert_eq!(limit.omega_m_rad_s, limit.omega_el_rad_s / 2.0);
        let limit = speed_limit(&I_REF_A, &PSI_REF_WB, 556.0, 0.4, 2.0)?;
        assert!((169.94..169.95).contains(&limit.omega_m_rad_s), "{limit:?}");
        Ok(())
    }

    /// The root meets eq. 20 and the speed is the largest feasible one: slightly faster
    /// violates eq. 19, slightly slower satisfies it.
    #[test]
    fn root_is_on_the_voltage_disk_and_maximal() -> Result<(), SpeedLimitError> {
        let cases = [
            (I_REF_A, PSI_REF_WB, 0.45),
            (
                Vector2::new(16.45, -31.99),
                Vector2::new(0.819, -0.417),
                0.45,
            ),
            (Vector2::new(3.0, 1.0), Vector2::new(0.3, 0.04), 0.0),
            (Vector2::new(-20.0, 5.0), Vector2::new(-0.9, 0.1), 2.0),
        ];
        for (i, psi, r) in cases {
            let limit = speed_limit(&i, &psi, 556.0, r, 2.0)?;
            let rho = 556.0 / 3f64.sqrt();
            let u = |omega: f64| (i * r + Vector2::new(-psi.y, psi.x) * omega).norm();
            let w = limit.omega_el_rad_s;
            assert!(w > 0.0);
            assert!((u(w) - rho).abs() < 1e-9 * rho, "{i:?}: |u| = {}", u(w));
            assert!(u(w * (1.0 + 1e-6)) > rho);
            assert!(u(w * (1.0 - 1e-6)) < rho);
        }
        Ok(())
    }

    #[test]
    fn degenerate_inputs_are_errors() {
        let err = |i, psi, u, r| speed_limit(&i, &psi, u, r, 2.0);
        assert_eq!(
            err(I_REF_A, Vector2::zeros(), 556.0, 0.45),
            Err(SpeedLimitError::ZeroFlux)
        );
        assert!(matches!(
            err(Vector2::new(1000.0, 0.0), PSI_REF_WB, 556.0, 0.45),
            Err(SpeedLimitError::Infeasible { .. })
        ));
        assert!(matches!(
            err(Vector2::new(f64::NAN, 0.0), PSI_REF_WB, 556.0, 0.45),
            Err(SpeedLimitError::InvalidInput { what: "current" })
        ));
        assert!(matches!(
            err(I_REF_A, PSI_REF_WB, 0.0, 0.45),
            Err(SpeedLimitError::InvalidInput { what: "u_dc" })
        ));
        assert!(matches!(
            err(I_REF_A, PSI_REF_WB, 556.0, -0.1),
            Err(SpeedLimitError::InvalidInput { .. })
        ));
    }
}
