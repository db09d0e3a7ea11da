//! The DC link shared by the RSM inverter and the load-machine inverter (back-to-back bench,
//! `[plant.dc_link]`).
//!
//! A capacitor `C` fed from a supply voltage `U_s` (the rectified grid) behind a resistance
//! `R` and a diode, so the supply delivers current but never takes energy back:
//!
//! `C du_dc/dt = i_supply - i_rsm - i_pmsm`, `i_supply = max(0, (U_s - u_dc)/R)`.
//!
//! `i_rsm` and `i_pmsm` are the inverters' DC-side currents (lossless inverters: `u_dc i_dc`
//! equals the AC power `3/2 u_ab . i_ab`). With `ideal = true` the DC link is the authors'
//! constant source (authors-simulation.md §3.2): `u_dc` never changes.

use rsm_config::DcLinkConfig;

/// Supply current in A at DC-link voltage `u_dc_v` (diode: never negative).
pub fn supply_current_a(dc_link: &DcLinkConfig, u_dc_v: f64) -> f64 {
    ((dc_link.supply_voltage_v - u_dc_v) / dc_link.source_resistance_ohm).max(0.0)
}

/// `du_dc/dt` in V/s for the total inverter DC current `i_load_a` (positive = drawn from
/// the link); zero with `ideal` (the voltage is constant).
#[inline]
pub fn voltage_derivative_v_s(dc_link: &DcLinkConfig, u_dc_v: f64, i_load_a: f64) -> f64 {
    if dc_link.ideal {
        0.0
    } else {
        (supply_current_a(dc_link, u_dc_v) - i_load_a) / dc_link.capacitance_f
    }
}

/// The power the supply delivers into the link in W for the total inverter DC current
/// `i_load_a`: `u_dc i_supply`; with `ideal` exactly `u_dc i_load` (the source delivers or
/// absorbs whatever the inverters draw).
#[inline]
pub fn supply_power_w(dc_link: &DcLinkConfig, u_dc_v: f64, i_load_a: f64) -> f64 {
    if dc_link.ideal {
        u_dc_v * i_load_a
    } else {
        u_dc_v * supply_current_a(dc_link, u_dc_v)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn link() -> DcLinkConfig {
        DcLinkConfig {
            ideal: false,
            supply_voltage_v: 556.0,
            capacitance_f: 1.1e-3,
            source_resistance_ohm: 0.5,
            initial_voltage_v: 556.0,
        }
    }

    #[test]
    fn diode_blocks_reverse_current() {
        let dc = link();
        assert_eq!(supply_current_a(&dc, 600.0), 0.0);
        assert!((supply_current_a(&dc, 546.0) - 20.0).abs() < 1e-12);
        // Regenerating into a link above the supply voltage charges the capacitor.
        assert!(voltage_derivative_v_s(&dc, 600.0, -10.0) > 0.0);
        assert_eq!(supply_power_w(&dc, 600.0, -10.0), 0.0);
        let ideal = DcLinkConfig { ideal: true, ..dc };
        assert_eq!(voltage_derivative_v_s(&ideal, 500.0, 100.0), 0.0);
        assert_eq!(supply_power_w(&ideal, 500.0, 100.0), 50_000.0);
    }
}
