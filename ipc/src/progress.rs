//! The recorder's progress in shared memory: how far it has drained every stream, so that
//! a lockstep plant can wait for a recorder that falls behind (lossless lockstep).
//!
//! A lockstep loop runs as fast as the machine allows (tens of thousands of cycles per
//! second), and the recorder's subscriber buffers hold [`crate::services::RECORDER_BUFFER_SAMPLES`]
//! samples per stream; with iceoryx2's safe overflow a publisher never waits, so a
//! recorder that is descheduled, compressing a chunk or stopped would lose the oldest
//! samples. After each pass over its inputs the recorder stores the number of cycles of
//! which it holds every stream's sample ([`RecorderProgress::publish`]); the lockstep plant
//! reads it once per cycle (one atomic load) and, when it is more than
//! [`LOCKSTEP_RECORDER_LAG_CYCLES`] cycles ahead, waits ([`RecorderProgress::cycles`]). In
//! realtime the plant never reads it: a slow recorder never stalls the loop, and what it
//! loses shows as gaps in `seq` (counted and reported).
//!
//! The file is `/dev/shm/rsm-hil.<run id>.recorder.progress` (mode 0600), one page, opened
//! by the recorder and the plant; removed by the last drop or
//! [`crate::doorbell::remove_run_doorbells`].

use core::ptr::NonNull;
use core::sync::atomic::{AtomicU64, Ordering};
use std::path::{Path, PathBuf};

use crate::doorbell::{DOORBELL_DIRECTORY, DoorbellError, map_shared_page, unmap_shared_page};
use crate::names::ServiceNames;

/// How many cycles a lockstep plant may run ahead of the recorder: a quarter of the
/// recorder's buffer, so that a recorder pass (which drains up to a buffer of every
/// stream) always finds the oldest sample still there.
pub const LOCKSTEP_RECORDER_LAG_CYCLES: u64 = crate::services::RECORDER_BUFFER_SAMPLES as u64 / 4;

/// The progress file of `names`' run.
pub fn progress_path(names: &ServiceNames) -> PathBuf {
    Path::new(DOORBELL_DIRECTORY).join(format!(
        "rsm-hil.{}.recorder.progress",
        names.run_id().as_str()
    ))
}

/// The recorder's progress of one run (module documentation).
#[derive(Debug)]
pub struct RecorderProgress {
    cycles: NonNull<AtomicU64>,
    path: PathBuf,
}

// SAFETY: the mapping is process-shared memory accessed only through an atomic; valid
// until drop.
unsafe impl Send for RecorderProgress {}
// SAFETY: as above.
unsafe impl Sync for RecorderProgress {}

impl RecorderProgress {
    /// Opens (or creates, mode 0600) the progress of `names`' run.
    pub fn open(names: &ServiceNames) -> Result<Self, DoorbellError> {
        let path = progress_path(names);
        let cycles = map_shared_page(&path)?.cast::<AtomicU64>();
        Ok(Self { cycles, path })
    }

    /// The file.
    pub fn path(&self) -> &Path {
        &self.path
    }

    fn word(&self) -> &AtomicU64 {
        // SAFETY: the page-aligned mapping is valid until drop.
        unsafe { self.cycles.as_ref() }
    }

    /// Recorder side: every stream's samples of cycles `0..cycles` are in the recorder's
    /// hands (recorded, or lost and counted). Never decreases the stored value.
    pub fn publish(&self, cycles: u64) {
        self.word().fetch_max(cycles, Ordering::Release);
    }

    /// Plant side: the cycles the recorder holds (0 before its first pass).
    pub fn cycles(&self) -> u64 {
        self.word().load(Ordering::Acquire)
    }
}

impl Drop for RecorderProgress {
    fn drop(&mut self) {
        unmap_shared_page(self.cycles.cast(), &self.path);
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::names::RunId;

    /// Both sides see one value; it never goes back; the file is the user's only.
    #[test]
    fn shared_monotone_private() {
        use std::os::unix::fs::PermissionsExt;
        let names = ServiceNames::new(
            RunId::new(&format!("progress-{}", std::process::id())).expect("run id"),
        );
        let recorder = RecorderProgress::open(&names).expect("open");
        let plant = RecorderProgress::open(&names).expect("open");
        assert_eq!(plant.cycles(), 0);
        recorder.publish(42);
        assert_eq!(plant.cycles(), 42);
        recorder.publish(7);
        assert_eq!(plant.cycles(), 42);
        let mode = std::fs::metadata(recorder.path())
            .expect("metadata")
            .permissions()
            .mode();
        assert_eq!(mode & 0o777, 0o600);
        let path = recorder.path().to_path_buf();
        drop(recorder);
        drop(plant);
        assert!(!path.exists());
    }
}
