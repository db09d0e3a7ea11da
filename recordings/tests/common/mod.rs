//! Shared by the recording tests: a recording of `n` cycles of every stream, in memory.

use std::io::Cursor;

use rsm_ipc::fixtures::Fixture;
use rsm_ipc::{Actuation, ControllerState, CycleTiming, Measurement, PlantTruth, Setpoint};
use rsm_recordings::{RecordingInfo, RecordingWriter, WriterOptions};

pub const CONFIG: &str = "[plant]\nrate_hz = 4000\n";
pub const RUN_ID: &str = "test-run";

pub fn info() -> RecordingInfo {
    RecordingInfo {
        run_id: RUN_ID.to_owned(),
        config_toml: CONFIG.to_owned(),
    }
}

/// Writes cycles `0..n` of every stream as a run would (interleaved), log time 250 us * k
/// plus the stream's position in the cycle.
pub fn write_cycles<W: std::io::Write + std::io::Seek>(
    writer: &mut RecordingWriter<W>,
    cycles: std::ops::Range<u64>,
) -> Result<(), rsm_recordings::writer::WriteError> {
    for k in cycles {
        let t = k * 250_000;
        writer.write(&Setpoint::fixture(k), t)?;
        writer.write(&Measurement::fixture(k), t + 1)?;
        writer.write(&ControllerState::fixture(k), t + 2)?;
        writer.write(&Actuation::fixture(k), t + 3)?;
        writer.write(&PlantTruth::fixture(k), t + 4)?;
        writer.write(&CycleTiming::fixture(k), t + 5)?;
    }
    Ok(())
}

/// A complete recording of cycles `0..n`.
pub fn recording(n: u64, options: &WriterOptions) -> Result<Vec<u8>, Box<dyn std::error::Error>> {
    let mut writer = RecordingWriter::new(Cursor::new(Vec::new()), &info(), options)?;
    write_cycles(&mut writer, 0..n)?;
    let (out, counts) = writer.finish_into_inner()?;
    assert_eq!(counts.total(), 6 * n);
    Ok(out.into_inner())
}
