//! The recorded form of every sample type is frozen: the schema text of each stream (and of
//! the previous `CycleTiming` layout) and the CDR bytes of fixture samples equal what
//! recordings made before the sample types were defined once (`rsm_ipc::sample_type!`)
//! hold. A reordered, renamed, retyped, added or dropped field, or any change of the
//! encoding, fails here, naming the type; the committed reference recording
//! (`tests/replay_reference.rs`) guards the same from the other side.

use rsm_ipc::fixtures::Fixture;
use rsm_ipc::{Actuation, ControllerState, CycleTiming, Measurement, PlantTruth, Setpoint, Stream};
use rsm_recordings::RecordedSample;
use rsm_recordings::schema::{cycle_timing_v1_schema, encode_message, stream_schema};

const HEADER: &str = "#[repr(C)] sample of rsm-hil, 8-byte fields, little-endian CDR.\n";

/// (stream, type name, the schema's field lines, message length), as recorded before.
const SCHEMAS: [(Stream, &str, &str, usize); 6] = [
    (
        Stream::Measurement,
        "rsm_hil::Measurement.v1",
        "uint64 seq\nuint64 t_sample_ns\nfloat64[3] i_abc_a\nfloat64 theta_m_rad\n\
         float64 omega_m_rad_s\nfloat64 u_dc_v\n",
        68,
    ),
    (
        Stream::Actuation,
        "rsm_hil::Actuation.v1",
        "uint64 seq\nfloat64[2] u_alpha_beta_v\nfloat64[3] duty_abc\nuint64 t_ctrl_rx_ns\n\
         uint64 t_ctrl_tx_ns\nuint64 ekf_ns\nuint64 feedback_ns\nuint64 preparation_ns\n\
         uint64 qp_iterations\nuint64 status\n",
        108,
    ),
    (
        Stream::Setpoint,
        "rsm_hil::Setpoint.v1",
        "uint64 seq\nfloat64 torque_ref_nm\nfloat64 speed_ref_rad_s\n",
        28,
    ),
    (
        Stream::ControllerState,
        "rsm_hil::ControllerState.v1",
        "uint64 seq\nfloat64[2] i_meas_dq_a\nfloat64[2] psi_est_dq_wb\nfloat64[2] v_est_dq_v\n\
         float64[2] i_ref_dq_a\nfloat64[2] psi_ref_dq_wb\nfloat64[2] u_ref_dq_v\n\
         float64[2] u_cmd_dq_v\nfloat64 omega_el_rad_s\nfloat64 u_dc_v\nuint64 qp_status\n\
         uint64 qp_iterations\n",
        156,
    ),
    (
        Stream::PlantTruth,
        "rsm_hil::PlantTruth.v1",
        "uint64 seq\nfloat64 t_s\nfloat64[2] i_dq_a\nfloat64[2] psi_dq_wb\n\
         float64 torque_rsm_nm\nfloat64 torque_load_nm\nfloat64 omega_m_rad_s\n\
         float64 theta_m_rad\nfloat64 u_dc_v\nfloat64[2] u_applied_dq_v\n",
        108,
    ),
    (
        Stream::CycleTiming,
        "rsm_hil::CycleTiming.v2",
        CYCLE_TIMING_V2_FIELDS,
        180,
    ),
];

const CYCLE_TIMING_V1_FIELDS: &str = "uint64 seq\nuint64 t_sample_ns\nuint64 t_ctrl_rx_ns\n\
     uint64 t_ctrl_tx_ns\nuint64 t_act_rx_ns\nuint64 turnaround_ns\nuint64 transport_in_ns\n\
     uint64 ekf_ns\nuint64 feedback_ns\nuint64 transport_out_ns\nuint64 flags\n";

const CYCLE_TIMING_V2_FIELDS: &str = concat!(
    "uint64 seq\nuint64 t_sample_ns\nuint64 t_ctrl_rx_ns\n",
    "uint64 t_ctrl_tx_ns\nuint64 t_act_rx_ns\nuint64 turnaround_ns\nuint64 transport_in_ns\n",
    "uint64 ekf_ns\nuint64 feedback_ns\nuint64 transport_out_ns\nuint64 flags\n",
    "uint64 wire_in_ns\nuint64 wire_out_ns\nuint64 board_status\nuint64 frames_lost\n",
    "uint64 frames_duplicated\nuint64 frames_reordered\nuint64 frames_bad_crc\n",
    "uint64 frames_malformed\nuint64 frames_wrong_session\nuint64 acts_late\n",
    "uint64 acts_missing\n"
);

#[test]
fn schema_texts_are_the_recorded_ones() {
    for (stream, type_name, fields, message_len) in SCHEMAS {
        let schema = stream_schema(stream);
        assert_eq!(schema.type_name, type_name);
        assert_eq!(
            schema.schema_text,
            format!("# {type_name}: {HEADER}{fields}"),
            "{type_name}"
        );
        assert_eq!(schema.message_len, message_len, "{type_name}");
    }
    let v1 = cycle_timing_v1_schema();
    assert_eq!(
        v1.schema_text,
        format!("# rsm_hil::CycleTiming.v1: {HEADER}{CYCLE_TIMING_V1_FIELDS}")
    );
    assert_eq!(v1.message_len, 92);
    assert_eq!(v1.schema_name, "rsm_hil/msg/CycleTiming");
}

/// FNV-1a 64 of `bytes`.
fn fnv1a(bytes: &[u8]) -> u64 {
    bytes.iter().fold(0xcbf2_9ce4_8422_2325, |h, &b| {
        (h ^ u64::from(b)).wrapping_mul(0x0100_0000_01b3)
    })
}

/// The messages (header and body) of fixtures 0, 1, 17 and 2^40: their length and digest.
fn messages<T: RecordedSample + Fixture>() -> (usize, u64) {
    let mut out = Vec::new();
    for k in [0, 1, 17, 1 << 40] {
        encode_message(&T::fixture(k), &mut out);
    }
    (out.len(), fnv1a(&out))
}

#[test]
fn cdr_bytes_are_the_recorded_ones() {
    assert_eq!(messages::<Measurement>(), (272, 0xf91d_ee79_e9da_ca43));
    assert_eq!(messages::<Setpoint>(), (112, 0xb836_44ad_8c9d_7e6a));
    assert_eq!(messages::<Actuation>(), (432, 0xde15_6ad2_c4c1_fd09));
    assert_eq!(messages::<ControllerState>(), (624, 0x006b_327a_fe38_b583));
    assert_eq!(messages::<PlantTruth>(), (432, 0x3232_80fa_5137_e840));
    assert_eq!(messages::<CycleTiming>(), (720, 0xd754_4498_a183_6bb6));
}
