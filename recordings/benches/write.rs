//! MCAP writing and reading of a 4 kHz run, release build:
//!
//! ```text
//! cargo bench -p rsm-recordings --bench write [-- --cycles N]
//! ```
//!
//! Writes N cycles of all six streams (6 N messages) to a file in the temp directory with
//! the default options (zstd, 1 MiB chunks, compression on the writing thread), timing
//! every `write` call: most only copy into zstd's input buffer; every 128 KiB of input zstd
//! compresses a block inline, and every chunk close flushes and writes the chunk, and those
//! calls stall the writer. Then reads the file back.

use std::error::Error;
use std::time::Instant;

use rsm_ipc::fixtures::Fixture;
use rsm_ipc::{
    Actuation, ControllerState, CycleTiming, LatencyHistogram, Measurement, PlantTruth, Setpoint,
    monotonic_now_ns,
};
use rsm_recordings::writer::WriteError;
use rsm_recordings::{
    RecordedSample, RecordingInfo, RecordingWriter, WriterOptions, read_recording,
};

/// A write call longer than this counts as a stall.
const STALL_NS: u64 = 100_000;

/// Durations of the write calls.
struct WriteTimes {
    histogram: LatencyHistogram,
    stalls: u64,
}

impl WriteTimes {
    fn write<T: RecordedSample, W: std::io::Write + std::io::Seek>(
        &mut self,
        writer: &mut RecordingWriter<W>,
        sample: &T,
        log_time_ns: u64,
    ) -> Result<(), WriteError> {
        let start = monotonic_now_ns();
        writer.write(sample, log_time_ns)?;
        let duration = monotonic_now_ns() - start;
        self.histogram.record(duration);
        self.stalls += u64::from(duration > STALL_NS);
        Ok(())
    }
}

fn main() -> Result<(), Box<dyn Error>> {
    let args: Vec<String> = std::env::args().collect();
    let cycles = args
        .iter()
        .position(|a| a == "--cycles")
        .and_then(|i| args.get(i + 1))
        .map(|n| n.parse::<u64>())
        .transpose()?
        .unwrap_or(100_000);
    let path =
        std::env::temp_dir().join(format!("rsm-recordings-bench-{}.mcap", std::process::id()));
    let info = RecordingInfo {
        run_id: "bench".to_owned(),
        config_toml: String::new(),
    };

    let mut times = WriteTimes {
        histogram: LatencyHistogram::new(),
        stalls: 0,
    };
    let started = Instant::now();
    let mut writer = RecordingWriter::create(&path, &info, &WriterOptions::default())?;
    for k in 0..cycles {
        let t = k * 250_000;
        times.write(&mut writer, &Setpoint::fixture(k), t)?;
        times.write(&mut writer, &Measurement::fixture(k), t)?;
        times.write(&mut writer, &ControllerState::fixture(k), t)?;
        times.write(&mut writer, &Actuation::fixture(k), t)?;
        times.write(&mut writer, &PlantTruth::fixture(k), t)?;
        times.write(&mut writer, &CycleTiming::fixture(k), t)?;
    }
    let written = started.elapsed();
    let finish_start = Instant::now();
    let counts = writer.finish()?;
    let finish = finish_start.elapsed();
    let size = std::fs::metadata(&path)?.len();
    let messages = counts.total();
    let total = written + finish;

    let read_start = Instant::now();
    let recording = read_recording(&path)?;
    let read = read_start.elapsed();
    std::fs::remove_file(&path)?;
    if recording.integrity.messages_read != messages {
        return Err("read back fewer messages than written".into());
    }

    let per_message_ns = total.as_nanos() as f64 / messages as f64;
    println!("MCAP recording of {cycles} cycles x 6 streams = {messages} messages");
    println!(
        "  write: {:.1} ms total ({:.0} ns/message, {:.2} M messages/s, {:.0}x a 4 kHz run's rate of 24k/s)",
        total.as_secs_f64() * 1e3,
        per_message_ns,
        1e3 / per_message_ns,
        1e9 / per_message_ns / 24_000.0
    );
    println!("  per write call: {}", times.histogram.summary());
    println!(
        "  write calls over {} us (zstd compressing a block or closing a chunk): {}; finish: {:.2} ms",
        STALL_NS / 1_000,
        times.stalls,
        finish.as_secs_f64() * 1e3
    );
    println!(
        "  file: {:.2} MB, {:.1} bytes/message",
        size as f64 / 1e6,
        size as f64 / messages as f64
    );
    println!(
        "  read back: {:.1} ms ({:.0} ns/message)",
        read.as_secs_f64() * 1e3,
        read.as_nanos() as f64 / messages as f64
    );
    Ok(())
}
