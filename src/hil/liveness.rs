//! Watching a peer process by pid: a Linux pidfd, which becomes readable when the process
//! exits (also while it is an unreaped zombie), checked with a zero-timeout `poll`.

/// A watched process.
#[derive(Debug)]
pub struct ProcessWatch {
    pid: i32,
    fd: i32,
}

/// Failure to watch a process.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
#[error("cannot watch process {pid}: pidfd_open failed with errno {errno}")]
pub struct WatchError {
    /// The process id.
    pub pid: i32,
    /// The errno of `pidfd_open` (ESRCH: no such process).
    pub errno: i32,
}

impl ProcessWatch {
    /// Watches process `pid`.
    pub fn new(pid: i32) -> Result<Self, WatchError> {
        // SAFETY: pidfd_open takes a pid and flags and returns a new descriptor or -1.
        let fd = unsafe { libc::syscall(libc::SYS_pidfd_open, pid, 0) };
        let errno = || std::io::Error::last_os_error().raw_os_error().unwrap_or(0);
        if fd < 0 {
            return Err(WatchError {
                pid,
                errno: errno(),
            });
        }
        let fd = i32::try_from(fd).map_err(|_| WatchError { pid, errno: 0 })?;
        Ok(Self { pid, fd })
    }

    /// The watched pid.
    pub fn pid(&self) -> i32 {
        self.pid
    }

    /// Whether the process has exited. One `poll` system call; never allocates.
    pub fn has_exited(&self) -> bool {
        let mut pfd = libc::pollfd {
            fd: self.fd,
            events: libc::POLLIN,
            revents: 0,
        };
        // SAFETY: `pfd` is one valid pollfd; timeout 0 returns at once.
        let rc = unsafe { libc::poll(&mut pfd, 1, 0) };
        rc > 0 && pfd.revents & (libc::POLLIN | libc::POLLHUP | libc::POLLERR) != 0
    }
}

impl Drop for ProcessWatch {
    fn drop(&mut self) {
        // SAFETY: `fd` is the descriptor this watch owns.
        unsafe { libc::close(self.fd) };
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_child_is_seen_running_then_exited() -> Result<(), Box<dyn std::error::Error>> {
        let mut child = std::process::Command::new("sleep").arg("5").spawn()?;
        let watch = ProcessWatch::new(i32::try_from(child.id())?)?;
        assert!(!watch.has_exited());
        child.kill()?;
        let deadline = std::time::Instant::now() + std::time::Duration::from_secs(5);
        while !watch.has_exited() && std::time::Instant::now() < deadline {
            std::thread::sleep(std::time::Duration::from_millis(1));
        }
        // seen exited before it is reaped (a zombie counts as exited)
        assert!(watch.has_exited());
        child.wait()?;
        Ok(())
    }

    #[test]
    fn a_missing_process_is_an_error() {
        assert!(ProcessWatch::new(i32::MAX).is_err());
    }
}
