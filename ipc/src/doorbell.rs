//! A futex doorbell in shared memory: the wake-up of the `futex` wait strategy.
//!
//! iceoryx2 0.10's default event is a unix datagram socket (about 7 system calls per wait,
//! 10-20 us one way across the vCPUs of the development VM, 5.5 us on one vCPU); its
//! semaphore variant waits with a timeout by yielding and sleeping in steps rather than
//! by blocking in the kernel. The doorbell is the smallest blocking wake-up that keeps a
//! timeout: one 32-bit counter and one waiter count in a 4 KiB shared-memory file per
//! [`EventDirection`] of a run, `FUTEX_WAIT` with a relative timeout on the counter and
//! `FUTEX_WAKE` only when somebody sleeps. Ringing a doorbell nobody waits on costs one
//! atomic add and one load, no system call.
//!
//! The file is `/dev/shm/rsm-hil.<run id>.<direction>.doorbell`, created with mode 0600
//! by whichever process opens it first (both sides open both directions at start-up);
//! [`Doorbell`]'s drop removes it, and [`remove_run_doorbells`] removes what a killed
//! process left.
//!
//! # Lost wake-ups
//!
//! The publisher publishes the sample, then increments the counter, then reads the waiter
//! count (all sequentially consistent). The waiter increments the waiter count, reads the
//! counter as `v`, polls the subscriber once more, and sleeps only while the counter still
//! equals `v` (the kernel compares atomically). A sample published before the waiter read
//! `v` is found by the second poll; one published after it changes the counter, so the
//! futex does not sleep, or the publisher sees the waiter and wakes it.

use core::ptr::NonNull;
use core::sync::atomic::{AtomicU32, Ordering};
use std::ffi::CString;
use std::os::unix::ffi::OsStrExt;
use std::path::{Path, PathBuf};

use crate::names::{EventDirection, ServiceNames};

/// Directory of the doorbell files (tmpfs shared memory).
pub const DOORBELL_DIRECTORY: &str = "/dev/shm";
/// Size of a doorbell file and its mapping (one page).
const DOORBELL_BYTES: usize = 4096;

/// The words of a doorbell in shared memory.
#[repr(C)]
struct Words {
    /// Incremented by every ring; the futex word.
    rings: AtomicU32,
    /// Processes currently sleeping (or about to sleep) on `rings`.
    waiters: AtomicU32,
}

/// Failure to open a doorbell or the recorder's progress; names the file.
#[derive(Debug, thiserror::Error)]
pub enum DoorbellError {
    /// The file could not be opened or created.
    #[error(
        "{}: cannot open this run's shared-memory file (futex doorbell or recorder progress): {source} (is another user's run on this run id?)",
        path.display()
    )]
    Open {
        /// The doorbell file.
        path: PathBuf,
        /// The system's error.
        source: std::io::Error,
    },
    /// The file could not be sized or mapped.
    #[error("{}: cannot map this run's shared-memory file (futex doorbell or recorder progress): {source}", path.display())]
    Map {
        /// The doorbell file.
        path: PathBuf,
        /// The system's error.
        source: std::io::Error,
    },
}

/// What ended a [`Doorbell::sleep`].
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Sleep {
    /// The doorbell rang (or had rung since the counter was read).
    Rang,
    /// The timeout passed.
    TimedOut,
    /// A signal interrupted the sleep.
    Interrupted,
}

/// One direction's doorbell of a run (see the module documentation).
#[derive(Debug)]
pub struct Doorbell {
    words: NonNull<Words>,
    path: PathBuf,
}

// SAFETY: the mapping is process-shared memory accessed only through atomics; the pointer
// stays valid until drop unmaps it.
unsafe impl Send for Doorbell {}
// SAFETY: as above; every access is atomic.
unsafe impl Sync for Doorbell {}

/// The doorbell file of `direction` on `names`' run.
pub fn doorbell_path(names: &ServiceNames, direction: EventDirection) -> PathBuf {
    Path::new(DOORBELL_DIRECTORY).join(format!(
        "rsm-hil.{}.{}.doorbell",
        names.run_id().as_str(),
        direction.name()
    ))
}

/// Removes the shared-memory files of `names`' run (doorbells and the recorder's
/// progress; what a killed process left); returns how many were removed.
pub fn remove_run_doorbells(names: &ServiceNames) -> usize {
    [
        doorbell_path(names, EventDirection::PlantToController),
        doorbell_path(names, EventDirection::ControllerToPlant),
        crate::progress::progress_path(names),
    ]
    .iter()
    .filter(|path| std::fs::remove_file(path).is_ok())
    .count()
}

impl Doorbell {
    /// Opens (or creates, mode 0600) the doorbell of `direction` on `names`' run.
    pub fn open(names: &ServiceNames, direction: EventDirection) -> Result<Self, DoorbellError> {
        Self::open_path(doorbell_path(names, direction))
    }

    /// Opens (or creates, mode 0600) a doorbell file at `path`.
    pub fn open_path(path: PathBuf) -> Result<Self, DoorbellError> {
        let words = map_shared_page(&path)?.cast::<Words>();
        Ok(Self { words, path })
    }

    /// The file.
    pub fn path(&self) -> &Path {
        &self.path
    }

    fn words(&self) -> &Words {
        // SAFETY: the mapping is valid and aligned (page aligned) until drop.
        unsafe { self.words.as_ref() }
    }

    /// Rings: increments the counter and wakes the sleepers, if any. No system call when
    /// nobody sleeps. Never allocates.
    pub fn ring(&self) {
        let words = self.words();
        words.rings.fetch_add(1, Ordering::SeqCst);
        if words.waiters.load(Ordering::SeqCst) > 0 {
            futex_wake(&words.rings);
        }
    }

    /// Announces a sleeper and returns the counter to pass to [`Self::sleep`]; poll the
    /// subscriber once more after this call, then sleep, then call [`Self::leave`].
    pub fn enter(&self) -> u32 {
        let words = self.words();
        words.waiters.fetch_add(1, Ordering::SeqCst);
        words.rings.load(Ordering::SeqCst)
    }

    /// Withdraws the sleeper announced by [`Self::enter`].
    pub fn leave(&self) {
        self.words().waiters.fetch_sub(1, Ordering::SeqCst);
    }

    /// Sleeps while the counter equals `observed`, at most `timeout_ns`. Never allocates.
    pub fn sleep(&self, observed: u32, timeout_ns: u64) -> Sleep {
        let timeout = libc::timespec {
            tv_sec: (timeout_ns / 1_000_000_000) as libc::time_t,
            tv_nsec: (timeout_ns % 1_000_000_000) as libc::c_long,
        };
        // SAFETY: FUTEX_WAIT on a valid, aligned u32 of the shared mapping (shared futex:
        // no FUTEX_PRIVATE_FLAG), with a valid relative timeout.
        let rc = unsafe {
            libc::syscall(
                libc::SYS_futex,
                self.words().rings.as_ptr(),
                libc::FUTEX_WAIT,
                observed,
                &timeout as *const libc::timespec,
                core::ptr::null::<u32>(),
                0u32,
            )
        };
        if rc == 0 {
            return Sleep::Rang;
        }
        match std::io::Error::last_os_error().raw_os_error() {
            Some(libc::ETIMEDOUT) => Sleep::TimedOut,
            Some(libc::EINTR) => Sleep::Interrupted,
            // EAGAIN: the counter had already changed.
            _ => Sleep::Rang,
        }
    }
}

impl Drop for Doorbell {
    fn drop(&mut self) {
        unmap_shared_page(self.words.cast(), &self.path);
    }
}

/// Opens (or creates, mode 0600, never following a symbolic link) the shared-memory file
/// `path`, sizes it to one page if it is new and maps it shared.
pub(crate) fn map_shared_page(path: &Path) -> Result<NonNull<u8>, DoorbellError> {
    let c_path = CString::new(path.as_os_str().as_bytes()).map_err(|e| DoorbellError::Open {
        path: path.to_path_buf(),
        source: std::io::Error::new(std::io::ErrorKind::InvalidInput, e),
    })?;
    // SAFETY: a valid NUL-terminated path; the returned descriptor is closed below.
    let fd = unsafe {
        libc::open(
            c_path.as_ptr(),
            libc::O_RDWR | libc::O_CREAT | libc::O_CLOEXEC | libc::O_NOFOLLOW,
            0o600 as libc::c_uint,
        )
    };
    if fd < 0 {
        return Err(DoorbellError::Open {
            path: path.to_path_buf(),
            source: std::io::Error::last_os_error(),
        });
    }
    let mapped = map(fd);
    // SAFETY: fd is an open descriptor of ours; the mapping (if any) outlives it.
    unsafe { libc::close(fd) };
    mapped.map_err(|source| DoorbellError::Map {
        path: path.to_path_buf(),
        source,
    })
}

/// Unmaps a page of [`map_shared_page`] and removes its file (the other side keeps its
/// mapping; a file already removed is no error).
pub(crate) fn unmap_shared_page(page: NonNull<u8>, path: &Path) {
    // SAFETY: the mapping of DOORBELL_BYTES made in `map`, unmapped once by its owner.
    unsafe { libc::munmap(page.as_ptr().cast(), DOORBELL_BYTES) };
    let _ = std::fs::remove_file(path);
}

/// Sizes (if new) and maps the shared-memory file `fd`.
fn map(fd: libc::c_int) -> Result<NonNull<u8>, std::io::Error> {
    // SAFETY: fstat into a zeroed stat of ours.
    let mut stat: libc::stat = unsafe { core::mem::zeroed() };
    if unsafe { libc::fstat(fd, &mut stat) } != 0 {
        return Err(std::io::Error::last_os_error());
    }
    // A file left or planted by someone else is not this run's (issue 15 point 5): it must be
    // this user's, with no group or other permission.
    // SAFETY: geteuid has no preconditions.
    let euid = unsafe { libc::geteuid() };
    if stat.st_uid != euid || stat.st_mode & 0o077 != 0 {
        return Err(std::io::Error::new(
            std::io::ErrorKind::PermissionDenied,
            format!(
                "the file belongs to uid {} with mode {:04o}; this run's files are uid {euid}'s \
                 alone (mode 0600)",
                stat.st_uid,
                stat.st_mode & 0o7777
            ),
        ));
    }
    // Growing a file another process created and mapped is harmless: new bytes are zero
    // and existing ones keep their values.
    if (stat.st_size as usize) < DOORBELL_BYTES
        // SAFETY: ftruncate of our descriptor.
        && unsafe { libc::ftruncate(fd, DOORBELL_BYTES as libc::off_t) } != 0
    {
        return Err(std::io::Error::last_os_error());
    }
    // SAFETY: a fresh shared mapping of our descriptor; checked for MAP_FAILED below.
    let ptr = unsafe {
        libc::mmap(
            core::ptr::null_mut(),
            DOORBELL_BYTES,
            libc::PROT_READ | libc::PROT_WRITE,
            libc::MAP_SHARED,
            fd,
            0,
        )
    };
    if ptr == libc::MAP_FAILED {
        return Err(std::io::Error::last_os_error());
    }
    NonNull::new(ptr.cast::<u8>()).ok_or_else(|| std::io::Error::other("mmap returned null"))
}

/// Wakes every sleeper of `word`.
fn futex_wake(word: &AtomicU32) {
    // SAFETY: FUTEX_WAKE on a valid, aligned u32 of the shared mapping.
    unsafe {
        libc::syscall(
            libc::SYS_futex,
            word.as_ptr(),
            libc::FUTEX_WAKE,
            i32::MAX,
            core::ptr::null::<libc::timespec>(),
            core::ptr::null::<u32>(),
            0u32,
        );
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::names::RunId;

    fn names(tag: &str) -> ServiceNames {
        ServiceNames::new(
            RunId::new(&format!("doorbell-{tag}-{}", std::process::id())).expect("run id"),
        )
    }

    fn refusal(opened: Result<Doorbell, DoorbellError>) -> String {
        match opened {
            Ok(_) => panic!("the file was accepted"),
            Err(e) => e.to_string(),
        }
    }

    /// A doorbell file that is not this user's alone (group or other bits, or another
    /// owner) is refused with the path, the owner and the mode, and left as it is.
    #[test]
    fn a_file_of_another_user_or_with_open_modes_is_refused() {
        use std::os::unix::fs::PermissionsExt;
        let names = names("foreign");
        let path = doorbell_path(&names, EventDirection::PlantToController);
        std::fs::write(&path, [0_u8; 8]).expect("planted file");
        std::fs::set_permissions(&path, std::fs::Permissions::from_mode(0o644)).expect("chmod");
        let err = refusal(Doorbell::open_path(path.clone()));
        assert!(
            err.contains(&path.display().to_string()) && err.contains("mode 0644"),
            "{err}"
        );
        std::fs::set_permissions(&path, std::fs::Permissions::from_mode(0o600)).expect("chmod");
        // SAFETY: geteuid has no preconditions.
        if unsafe { libc::geteuid() } == 0 {
            // As root, hand the file to another uid: refused for its owner.
            std::os::unix::fs::chown(&path, Some(4242), None).expect("chown");
            let err = refusal(Doorbell::open_path(path.clone()));
            assert!(err.contains("uid 4242"), "{err}");
        }
        assert!(path.exists(), "a refused file is not removed");
        std::fs::remove_file(&path).expect("clean up");
        // This user's 0600 file is accepted.
        let bell = Doorbell::open_path(path.clone()).expect("own file");
        drop(bell);
    }

    /// A ring before the sleep (counter changed since `enter`) ends the sleep at once; a
    /// sleep without a ring times out after its timeout.
    #[test]
    fn ring_before_sleep_is_not_lost_and_timeout_holds() {
        let names = names("order");
        let a = Doorbell::open(&names, EventDirection::PlantToController).expect("open");
        let b = Doorbell::open(&names, EventDirection::PlantToController).expect("open");
        let observed = b.enter();
        a.ring();
        let t0 = std::time::Instant::now();
        assert_eq!(b.sleep(observed, 1_000_000_000), Sleep::Rang);
        assert!(t0.elapsed() < std::time::Duration::from_millis(100));
        b.leave();
        let observed = b.enter();
        let t0 = std::time::Instant::now();
        assert_eq!(b.sleep(observed, 20_000_000), Sleep::TimedOut);
        let waited = t0.elapsed();
        b.leave();
        assert!(waited >= std::time::Duration::from_millis(20), "{waited:?}");
    }

    /// A ring from another thread wakes a sleeper long before its timeout.
    #[test]
    fn ring_wakes_a_sleeper() {
        let names = names("wake");
        let sleeper = Doorbell::open(&names, EventDirection::ControllerToPlant).expect("open");
        let path = sleeper.path().to_path_buf();
        let ringer = std::thread::spawn(move || {
            let bell = Doorbell::open_path(path).expect("open");
            std::thread::sleep(std::time::Duration::from_millis(30));
            bell.ring();
            // Keep the mapping until the sleeper had time to wake.
            std::thread::sleep(std::time::Duration::from_millis(50));
        });
        let observed = sleeper.enter();
        let t0 = std::time::Instant::now();
        let outcome = sleeper.sleep(observed, 5_000_000_000);
        let waited = t0.elapsed();
        sleeper.leave();
        ringer.join().expect("ringer");
        assert_eq!(outcome, Sleep::Rang);
        assert!(waited < std::time::Duration::from_secs(2), "{waited:?}");
    }

    /// The file is the user's alone (mode 0600) and gone after the last drop.
    #[test]
    fn file_mode_and_removal() {
        use std::os::unix::fs::PermissionsExt;
        let names = names("mode");
        let bell = Doorbell::open(&names, EventDirection::PlantToController).expect("open");
        let path = bell.path().to_path_buf();
        let mode = std::fs::metadata(&path)
            .expect("metadata")
            .permissions()
            .mode();
        assert_eq!(mode & 0o777, 0o600, "{mode:o}");
        drop(bell);
        assert!(!path.exists());
        let _left = Doorbell::open(&names, EventDirection::ControllerToPlant).expect("open");
        std::mem::forget(_left);
        assert_eq!(remove_run_doorbells(&names), 1);
    }
}
