//! The rigid test-bench shaft (authors-simulation.md §3.7):
//! `Theta dω_m/dt = m_RSM + m_PMSM + m_fr(ω_m)`, `dθ_m/dt = ω_m`.
//!
//! The friction torque comes from the measured table of the coupled machines
//! (`shaft.coupled_friction_*` in the machine data), linearly interpolated and held
//! constant beyond its ends; it opposes the motion. The authors disabled it (`MFR_LUT =
//! lut_fr.m*0`), so it is off by default.

use crate::error::PlantError;

/// Friction torque magnitude table over the mechanical speed.
#[derive(Clone, Debug, PartialEq)]
pub struct FrictionTable {
    speed_rad_s: Vec<f64>,
    friction_nm: Vec<f64>,
}

impl FrictionTable {
    /// Builds the table; `speed_rad_s` must be strictly increasing, both finite and of the
    /// same length (at least 2).
    pub fn new(speed_rad_s: Vec<f64>, friction_nm: Vec<f64>) -> Result<Self, PlantError> {
        let invalid = |reason: &str| PlantError::InvalidParameter {
            name: "shaft friction table",
            reason: reason.to_owned(),
        };
        if speed_rad_s.len() != friction_nm.len() || speed_rad_s.len() < 2 {
            return Err(invalid(
                "speed and torque columns need the same length, at least 2",
            ));
        }
        if speed_rad_s
            .iter()
            .chain(&friction_nm)
            .any(|v| !v.is_finite())
        {
            return Err(invalid("all entries must be finite"));
        }
        if speed_rad_s.windows(2).any(|w| w[1] <= w[0]) {
            return Err(invalid("speeds must be strictly increasing"));
        }
        Ok(Self {
            speed_rad_s,
            friction_nm,
        })
    }

    /// The table value at `omega_m_rad_s` (the friction torque magnitude with the sign of the
    /// speed), linear between points, constant beyond the ends.
    pub fn table_value_nm(&self, omega_m_rad_s: f64) -> f64 {
        let speeds = &self.speed_rad_s;
        let values = &self.friction_nm;
        let n = speeds.len();
        let upper = speeds.partition_point(|&w| w < omega_m_rad_s);
        if upper == 0 {
            return values[0];
        }
        if upper >= n {
            return values[n - 1];
        }
        let (w0, w1) = (speeds[upper - 1], speeds[upper]);
        let (f0, f1) = (values[upper - 1], values[upper]);
        f0 + (f1 - f0) * (omega_m_rad_s - w0) / (w1 - w0)
    }

    /// Friction torque acting on the shaft in N*m: opposes the motion.
    pub fn torque_nm(&self, omega_m_rad_s: f64) -> f64 {
        -self.table_value_nm(omega_m_rad_s)
    }
}

/// Shaft parameters.
#[derive(Clone, Debug, PartialEq)]
pub struct ShaftParams {
    /// Total inertia Theta of both rotors and the coupling in kg*m^2 (0.0352).
    pub inertia_kg_m2: f64,
    /// Friction table; `None` = no friction (the authors' setting).
    pub friction: Option<FrictionTable>,
}

impl ShaftParams {
    /// Friction torque on the shaft in N*m (zero when disabled).
    #[inline]
    pub fn friction_torque_nm(&self, omega_m_rad_s: f64) -> f64 {
        self.friction
            .as_ref()
            .map_or(0.0, |table| table.torque_nm(omega_m_rad_s))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn interpolates_opposes_motion_and_holds_ends() -> Result<(), PlantError> {
        let table = FrictionTable::new(vec![-2.0, -1.0, 1.0, 2.0], vec![-0.6, -0.5, 0.5, 0.7])?;
        assert_eq!(table.torque_nm(0.0), 0.0);
        assert!((table.torque_nm(1.5) + 0.6).abs() < 1e-15);
        assert!((table.torque_nm(-1.5) - 0.55).abs() < 1e-15);
        assert_eq!(table.torque_nm(100.0), -0.7);
        assert_eq!(table.torque_nm(-100.0), 0.6);
        assert!(FrictionTable::new(vec![0.0, 0.0], vec![1.0, 1.0]).is_err());
        assert!(FrictionTable::new(vec![0.0, 1.0], vec![1.0]).is_err());
        assert!(FrictionTable::new(vec![0.0, f64::NAN], vec![1.0, 1.0]).is_err());
        Ok(())
    }
}
