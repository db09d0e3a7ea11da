//! What `rsm_ipc::sample_type!` derives from one definition: the field table, `seq`, the
//! words, `value_bits`. The generated `value_bits` equal the hand-written ones they replace
//! (kept here as the reference, word for word), and a field added to a definition shows up
//! in all of them with nothing else changed.

use rsm_ipc::fixtures::Fixture;
use rsm_ipc::{
    Actuation, ControllerState, CycleTiming, FieldKind, Measurement, PlantTruth, SampleType,
    Sequenced, Setpoint, Word,
};

/// The `value_bits` as they were written by hand before the one definition.
mod hand_written {
    use super::*;

    pub fn measurement(m: &Measurement) -> [u64; 8] {
        let [a, b, c] = m.i_abc_a.map(f64::to_bits);
        [
            m.seq,
            m.t_sample_ns,
            a,
            b,
            c,
            m.theta_m_rad.to_bits(),
            m.omega_m_rad_s.to_bits(),
            m.u_dc_v.to_bits(),
        ]
    }

    pub fn setpoint(s: &Setpoint) -> [u64; 3] {
        [
            s.seq,
            s.torque_ref_nm.to_bits(),
            s.speed_ref_rad_s.to_bits(),
        ]
    }

    pub fn actuation(a: &Actuation) -> [u64; 8] {
        let [ua, ub] = a.u_alpha_beta_v.map(f64::to_bits);
        let [da, db, dc] = a.duty_abc.map(f64::to_bits);
        [a.seq, ua, ub, da, db, dc, a.qp_iterations, a.status]
    }

    pub fn state(s: &ControllerState) -> [u64; 19] {
        let pairs = [
            s.i_meas_dq_a,
            s.psi_est_dq_wb,
            s.v_est_dq_v,
            s.i_ref_dq_a,
            s.psi_ref_dq_wb,
            s.u_ref_dq_v,
            s.u_cmd_dq_v,
        ];
        let mut words = [0; 19];
        words[0] = s.seq;
        for (k, pair) in pairs.iter().enumerate() {
            words[1 + 2 * k] = pair[0].to_bits();
            words[2 + 2 * k] = pair[1].to_bits();
        }
        words[15] = s.omega_el_rad_s.to_bits();
        words[16] = s.u_dc_v.to_bits();
        words[17] = s.qp_status;
        words[18] = s.qp_iterations;
        words
    }

    pub fn truth(t: &PlantTruth) -> [u64; 13] {
        let f = f64::to_bits;
        [
            t.seq,
            f(t.t_s),
            f(t.i_dq_a[0]),
            f(t.i_dq_a[1]),
            f(t.psi_dq_wb[0]),
            f(t.psi_dq_wb[1]),
            f(t.torque_rsm_nm),
            f(t.torque_load_nm),
            f(t.omega_m_rad_s),
            f(t.theta_m_rad),
            f(t.u_dc_v),
            f(t.u_applied_dq_v[0]),
            f(t.u_applied_dq_v[1]),
        ]
    }
}

/// The generated `value_bits` are the hand-written ones, bit for bit, for fixtures whose
/// every field differs (NaN payloads and negative zero included).
#[test]
fn value_bits_are_the_hand_written_ones() {
    for k in [0, 1, 17, 1 << 40] {
        let m = Measurement::fixture(k);
        assert_eq!(m.value_bits(), hand_written::measurement(&m));
        let s = Setpoint::fixture(k);
        assert_eq!(s.value_bits(), hand_written::setpoint(&s));
        let a = Actuation::fixture(k);
        assert_eq!(a.value_bits(), hand_written::actuation(&a));
        let c = ControllerState::fixture(k);
        assert_eq!(c.value_bits(), hand_written::state(&c));
        let t = PlantTruth::fixture(k);
        assert_eq!(t.value_bits(), hand_written::truth(&t));
    }
    let odd = Measurement {
        i_abc_a: [f64::from_bits(0x7ff8_0000_dead_beef), -0.0, f64::INFINITY],
        ..Measurement::fixture(3)
    };
    assert_eq!(odd.value_bits(), hand_written::measurement(&odd));
}

/// `seq()` is the field, `word(i)` the i-th word with its type, `from_words` the inverse of
/// the words, and the field table covers the struct exactly.
fn words_round_trip<T: SampleType + Sequenced + Fixture>() {
    let sample = T::fixture(42);
    assert_eq!(sample.seq(), 42, "{}", T::TYPE_NAME);
    let mut words = Vec::new();
    sample.for_each_word(|w| words.push(w));
    assert_eq!(words.len(), T::WORDS);
    assert_eq!(words[0], Word::U64(42));
    for (i, w) in words.iter().enumerate() {
        assert_eq!(
            sample.word(i).map(Word::bits),
            Some(w.bits()),
            "{}",
            T::TYPE_NAME
        );
    }
    assert_eq!(sample.word(T::WORDS), None);
    let bits: Vec<_> = words.iter().map(|w| w.bits()).collect();
    assert_eq!(T::from_words(bits.iter().copied()), Some(sample));
    assert_eq!(T::from_words(bits[..T::WORDS - 1].iter().copied()), None);
    let table_words: usize = T::FIELDS.iter().map(|f| f.kind.words()).sum();
    assert_eq!(8 * table_words, size_of::<T>(), "{}", T::TYPE_NAME);
    // Each word's type is its field's.
    let kinds = T::FIELDS
        .iter()
        .flat_map(|f| std::iter::repeat_n(f.kind, f.kind.words()));
    for (w, kind) in words.iter().zip(kinds) {
        assert_eq!(matches!(w, Word::U64(_)), kind == FieldKind::U64);
    }
}

#[test]
fn every_type_has_its_words() {
    words_round_trip::<Measurement>();
    words_round_trip::<Setpoint>();
    words_round_trip::<Actuation>();
    words_round_trip::<ControllerState>();
    words_round_trip::<PlantTruth>();
    words_round_trip::<CycleTiming>();
}

/// The field tables carry the units and the wall-clock marks the definitions give.
#[test]
fn field_tables_carry_units_and_wall_clock_marks() {
    let m = Measurement::FIELDS;
    assert_eq!(m[2].name, "i_abc_a");
    assert_eq!(m[2].kind, FieldKind::F64Array(3));
    assert_eq!(m[2].unit, "A");
    assert_eq!(m[4].unit, "rad/s");
    let wall_clock: Vec<_> = Actuation::FIELDS
        .iter()
        .filter(|f| f.wall_clock)
        .map(|f| f.name)
        .collect();
    assert_eq!(
        wall_clock,
        [
            "t_ctrl_rx_ns",
            "t_ctrl_tx_ns",
            "ekf_ns",
            "feedback_ns",
            "preparation_ns"
        ]
    );
    assert!(ControllerState::FIELDS.iter().all(|f| !f.wall_clock));
    // CycleTiming: the sequence number, the flags and the counters; no instant or duration.
    let timing = CycleTiming::fixture(5);
    assert_eq!(
        timing.value_bits(),
        [
            5,
            timing.flags,
            timing.board_status,
            timing.frames_lost,
            timing.frames_duplicated,
            timing.frames_reordered,
            timing.frames_bad_crc,
            timing.frames_malformed,
            timing.frames_wrong_session,
            timing.acts_late,
            timing.acts_missing,
        ]
    );
}

rsm_ipc::sample_type! {
    /// A sample made for this test.
    pub struct Probe as "rsm_hil::Probe.v1" {
        /// Sequence number.
        seq: u64 [""],
        /// A pair in V.
        pair_v: [f64; 2] ["V"],
        /// An instant in ns, not compared.
        t_ns: u64 ["ns", wall_clock],
    }
}

rsm_ipc::sample_type! {
    /// [`Probe`] with one field added to its definition, and nothing else.
    pub struct ProbeWithSpeed as "rsm_hil::ProbeWithSpeed.v1" {
        /// Sequence number.
        seq: u64 [""],
        /// A pair in V.
        pair_v: [f64; 2] ["V"],
        /// An instant in ns, not compared.
        t_ns: u64 ["ns", wall_clock],
        /// The added field.
        speed_rad_s: f64 ["rad/s"],
    }
}

/// Adding a field touches one place: the definition. The struct, its size, its field table,
/// its words, its `value_bits` and its fixture all follow.
#[test]
fn an_added_field_follows_everywhere() {
    assert_eq!(size_of::<Probe>(), 4 * 8);
    assert_eq!(size_of::<ProbeWithSpeed>(), 5 * 8);
    assert_eq!(Probe::WORDS, 4);
    assert_eq!(ProbeWithSpeed::WORDS, 5);
    assert_eq!(Probe::VALUE_WORDS, 3);
    assert_eq!(ProbeWithSpeed::VALUE_WORDS, 4);
    let names: Vec<_> = ProbeWithSpeed::FIELDS.iter().map(|f| f.name).collect();
    assert_eq!(names, ["seq", "pair_v", "t_ns", "speed_rad_s"]);
    assert_eq!(ProbeWithSpeed::FIELDS[3].kind, FieldKind::F64);
    assert_eq!(ProbeWithSpeed::FIELDS[3].unit, "rad/s");
    let p = ProbeWithSpeed {
        seq: 9,
        pair_v: [1.5, -2.5],
        t_ns: 77,
        speed_rad_s: 314.0,
    };
    assert_eq!(p.seq(), 9);
    assert_eq!(
        p.value_bits(),
        [9, 1.5f64.to_bits(), (-2.5f64).to_bits(), 314.0f64.to_bits()]
    );
    assert_eq!(p.word(4), Some(Word::F64(314.0)));
    // The fixture sets the new word too: distinct from every other.
    let f = ProbeWithSpeed::fixture(2);
    assert_eq!(f.seq, 2);
    assert_eq!(f.t_ns, 2_003);
    assert!(f.speed_rad_s != f.pair_v[0] && f.speed_rad_s != f.pair_v[1]);
}
