//! The numbers of the controller's outputs that a re-run compares: every field of
//! [`Actuation`] except its timestamps and stage durations, and every field of
//! [`ControllerState`] (it has no timing fields). The controller is deterministic in
//! exactly these (`rsm_controller::CurrentController`).

use rsm_ipc::{Actuation, ControllerState};

/// A compared number, with its type kept so that equality is bit equality.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Value {
    /// A floating-point field.
    F64(f64),
    /// An integer field (sequence numbers, counts, flags).
    U64(u64),
}

impl Value {
    /// The value's bits: two values are identical when their bits are.
    pub fn bits(self) -> u64 {
        match self {
            Self::F64(x) => x.to_bits(),
            Self::U64(n) => n,
        }
    }

    /// The value as a number (integers above 2^53 round).
    pub fn as_f64(self) -> f64 {
        match self {
            Self::F64(x) => x,
            Self::U64(n) => n as f64,
        }
    }
}

/// A compared field of `T`: its name, as `actuation.duty_abc[1]`, and how to read it.
#[derive(Debug, Clone, Copy)]
pub struct Field<T> {
    /// Dotted name of the field, with the array index.
    pub name: &'static str,
    /// Reads the field.
    pub get: fn(&T) -> Value,
}

macro_rules! fields {
    ($t:ty, $prefix:literal: $($kind:ident $field:ident $([$i:literal])?),+ $(,)?) => {
        [$(Field::<$t> {
            name: concat!($prefix, ".", stringify!($field) $(, "[", stringify!($i), "]")?),
            get: |s: &$t| Value::$kind(s.$field $([$i])?),
        }),+]
    };
}

/// The compared fields of [`Actuation`] (not `t_ctrl_rx_ns`, `t_ctrl_tx_ns`, `ekf_ns`,
/// `feedback_ns`, `preparation_ns`).
pub const ACTUATION_FIELDS: [Field<Actuation>; 8] = fields!(Actuation, "actuation":
    U64 seq,
    F64 u_alpha_beta_v[0], F64 u_alpha_beta_v[1],
    F64 duty_abc[0], F64 duty_abc[1], F64 duty_abc[2],
    U64 qp_iterations, U64 status,
);

/// The compared fields of [`ControllerState`]: all of them.
pub const STATE_FIELDS: [Field<ControllerState>; 19] = fields!(ControllerState, "state":
    U64 seq,
    F64 i_meas_dq_a[0], F64 i_meas_dq_a[1],
    F64 psi_est_dq_wb[0], F64 psi_est_dq_wb[1],
    F64 v_est_dq_v[0], F64 v_est_dq_v[1],
    F64 i_ref_dq_a[0], F64 i_ref_dq_a[1],
    F64 psi_ref_dq_wb[0], F64 psi_ref_dq_wb[1],
    F64 u_ref_dq_v[0], F64 u_ref_dq_v[1],
    F64 u_cmd_dq_v[0], F64 u_cmd_dq_v[1],
    F64 omega_el_rad_s, F64 u_dc_v,
    U64 qp_status, U64 qp_iterations,
);

#[cfg(test)]
mod tests {
    use super::*;

    /// Every field but the timing ones is read, each from its own place: changing one
    /// field changes exactly the value of its entry.
    #[test]
    fn each_field_reads_its_own_number() {
        let base = Actuation::default();
        let mut changed = base;
        changed.duty_abc[1] = 0.25;
        let differing: Vec<_> = ACTUATION_FIELDS
            .iter()
            .filter(|f| (f.get)(&base).bits() != (f.get)(&changed).bits())
            .map(|f| f.name)
            .collect();
        assert_eq!(differing, ["actuation.duty_abc[1]"]);

        let mut timing = base;
        timing.t_ctrl_rx_ns = 5;
        timing.feedback_ns = 7;
        assert!(
            ACTUATION_FIELDS
                .iter()
                .all(|f| (f.get)(&base).bits() == (f.get)(&timing).bits())
        );

        let base = ControllerState::default();
        let mut changed = base;
        changed.u_cmd_dq_v[0] = -3.0;
        let differing: Vec<_> = STATE_FIELDS
            .iter()
            .filter(|f| (f.get)(&base).bits() != (f.get)(&changed).bits())
            .map(|f| f.name)
            .collect();
        assert_eq!(differing, ["state.u_cmd_dq_v[0]"]);
    }
}
