//! The numbers of the controller's outputs that a re-run compares: every word of every
//! field of [`Actuation`] except its wall-clock instants and stage durations, and every
//! field of [`ControllerState`] (it has no timing fields). The controller is deterministic
//! in exactly these (`rsm_controller::CurrentController`).
//!
//! The lists are not written here: they follow each sample type's one definition
//! (`rsm_ipc::sample_type!`), its field table read word by word, the fields marked
//! `wall_clock` left out (the same words as the type's `value_bits`).

use std::fmt;
use std::ops::Deref;
use std::sync::OnceLock;

use rsm_ipc::{Actuation, ControllerState, FieldKind, SampleType};

/// A compared number, with its type kept so that equality is bit equality (`bits`; `as_f64`
/// for the size of a difference).
pub type Value = rsm_ipc::Word;

/// A compared field of `T`: its name, as `actuation.duty_abc[1]`, and how to read it.
pub struct Field<T> {
    /// Dotted name of the field, with the array index.
    pub name: &'static str,
    /// Reads the field.
    pub get: Box<dyn Fn(&T) -> Value + Send + Sync>,
}

impl<T> fmt::Debug for Field<T> {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.debug_struct("Field").field("name", &self.name).finish()
    }
}

/// The compared fields of a sample type, named `<prefix>.<field>` (`[i]` for an element of
/// an array), built from the type's field table on first use. Dereferences to the slice of
/// [`Field`]s.
pub struct FieldList<T: 'static> {
    prefix: &'static str,
    fields: OnceLock<Vec<Field<T>>>,
}

impl<T: SampleType> FieldList<T> {
    /// The compared fields of `T`, their names starting with `prefix`.
    pub const fn new(prefix: &'static str) -> Self {
        Self {
            prefix,
            fields: OnceLock::new(),
        }
    }

    fn build(prefix: &str) -> Vec<Field<T>> {
        let mut fields = Vec::new();
        let mut first_word = 0;
        for info in T::FIELDS {
            let words = info.kind.words();
            if !info.wall_clock {
                for element in 0..words {
                    let name = match info.kind {
                        FieldKind::F64Array(_) => format!("{prefix}.{}[{element}]", info.name),
                        FieldKind::U64 | FieldKind::F64 => format!("{prefix}.{}", info.name),
                    };
                    let word = first_word + element;
                    fields.push(Field {
                        // Built once per list and kept for the life of the process, like
                        // the names of a `const` list.
                        name: name.leak(),
                        get: Box::new(move |sample: &T| {
                            sample
                                .word(word)
                                .expect("the word index comes from the type's own field table")
                        }),
                    });
                }
            }
            first_word += words;
        }
        fields
    }
}

impl<T: SampleType> Deref for FieldList<T> {
    type Target = [Field<T>];

    fn deref(&self) -> &[Field<T>] {
        self.fields.get_or_init(|| Self::build(self.prefix))
    }
}

impl<'a, T: SampleType> IntoIterator for &'a FieldList<T> {
    type Item = &'a Field<T>;
    type IntoIter = std::slice::Iter<'a, Field<T>>;

    fn into_iter(self) -> Self::IntoIter {
        self.iter()
    }
}

impl<T: SampleType> fmt::Debug for FieldList<T> {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.debug_list()
            .entries(self.iter().map(|field| field.name))
            .finish()
    }
}

/// The compared fields of [`Actuation`] (not `t_ctrl_rx_ns`, `t_ctrl_tx_ns`, `ekf_ns`,
/// `feedback_ns`, `preparation_ns`).
pub static ACTUATION_FIELDS: FieldList<Actuation> = FieldList::new("actuation");

/// The compared fields of [`ControllerState`]: all of them.
pub static STATE_FIELDS: FieldList<ControllerState> = FieldList::new("state");

#[cfg(test)]
mod tests {
    use super::*;
    use rsm_ipc::fixtures::Fixture;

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

    /// The lists are the ones that were written by hand before they followed the sample
    /// definitions: same names, same order, same numbers (the values of the type's
    /// `value_bits`), so reports and comparisons are unchanged.
    #[test]
    fn the_lists_are_the_hand_written_ones() {
        let actuation: Vec<_> = ACTUATION_FIELDS.iter().map(|f| f.name).collect();
        assert_eq!(
            actuation,
            [
                "actuation.seq",
                "actuation.u_alpha_beta_v[0]",
                "actuation.u_alpha_beta_v[1]",
                "actuation.duty_abc[0]",
                "actuation.duty_abc[1]",
                "actuation.duty_abc[2]",
                "actuation.qp_iterations",
                "actuation.status",
            ]
        );
        let state: Vec<_> = STATE_FIELDS.iter().map(|f| f.name).collect();
        let mut expected = vec!["state.seq".to_owned()];
        for pair in [
            "i_meas_dq_a",
            "psi_est_dq_wb",
            "v_est_dq_v",
            "i_ref_dq_a",
            "psi_ref_dq_wb",
            "u_ref_dq_v",
            "u_cmd_dq_v",
        ] {
            expected.push(format!("state.{pair}[0]"));
            expected.push(format!("state.{pair}[1]"));
        }
        for scalar in ["omega_el_rad_s", "u_dc_v", "qp_status", "qp_iterations"] {
            expected.push(format!("state.{scalar}"));
        }
        assert_eq!(state, expected);

        let a = Actuation::fixture(7);
        let read: Vec<_> = ACTUATION_FIELDS
            .iter()
            .map(|f| (f.get)(&a).bits())
            .collect();
        assert_eq!(read, a.value_bits());
        assert!(matches!((ACTUATION_FIELDS[0].get)(&a), Value::U64(7)));
        assert!(matches!((ACTUATION_FIELDS[1].get)(&a), Value::F64(_)));
        let s = ControllerState::fixture(7);
        let read: Vec<_> = STATE_FIELDS.iter().map(|f| (f.get)(&s).bits()).collect();
        assert_eq!(read, s.value_bits());
        assert!(matches!((STATE_FIELDS[17].get)(&s), Value::U64(_)));
    }

    rsm_ipc::sample_type! {
        /// A sample made for this test.
        pub struct Probe as "rsm_hil::Probe.v1" {
            /// Sequence number.
            seq: u64 [""],
            /// A pair.
            pair_v: [f64; 2] ["V"],
            /// An instant, not compared.
            t_ns: u64 ["ns", wall_clock],
        }
    }

    rsm_ipc::sample_type! {
        /// [`Probe`] with one field added in its definition, and nothing else.
        pub struct ProbeWithCount as "rsm_hil::ProbeWithCount.v1" {
            /// Sequence number.
            seq: u64 [""],
            /// A pair.
            pair_v: [f64; 2] ["V"],
            /// An instant, not compared.
            t_ns: u64 ["ns", wall_clock],
            /// The added field.
            count: u64 [""],
        }
    }

    /// A field added to a sample's definition is compared by a re-run without any change
    /// here: the list of a type made for the test grows by exactly that field.
    #[test]
    fn an_added_field_is_compared() {
        let probe = FieldList::<Probe>::new("probe");
        let names: Vec<_> = probe.iter().map(|f| f.name).collect();
        assert_eq!(names, ["probe.seq", "probe.pair_v[0]", "probe.pair_v[1]"]);
        let grown = FieldList::<ProbeWithCount>::new("probe");
        let names: Vec<_> = grown.iter().map(|f| f.name).collect();
        assert_eq!(
            names,
            [
                "probe.seq",
                "probe.pair_v[0]",
                "probe.pair_v[1]",
                "probe.count"
            ]
        );
        let sample = ProbeWithCount {
            seq: 1,
            pair_v: [2.0, 3.0],
            t_ns: 4,
            count: 5,
        };
        assert!(matches!((grown[3].get)(&sample), Value::U64(5)));
    }
}
