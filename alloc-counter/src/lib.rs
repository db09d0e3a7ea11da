//! A counting global allocator for the "no allocation on the real-time path" tests.
//!
//! A test binary installs it once:
//!
//! ```text
//! #[global_allocator]
//! static ALLOCATOR: rsm_alloc_counter::CountingAllocator = rsm_alloc_counter::CountingAllocator;
//! ```
//!
//! and measures a closure with [`counted`]: the allocations (`alloc`, `alloc_zeroed`,
//! `realloc`) made by the calling thread while the closure runs, and optionally the
//! backtrace of the first one, so a failing test says where it allocated. Counting is per
//! thread: the test harness and tests running in parallel on other threads do not disturb
//! it. Counts nest: an inner [`counted`] call's allocations are not added to the enclosing
//! count, which resumes afterwards.
//!
//! For loops that run in other threads of the test (a process loop to its end), a window
//! opened and closed from the test thread ([`open_window`], [`close_window`]) selects the
//! steady state: [`watched`] runs a closure on a thread and records, with a backtrace each,
//! the allocations that thread makes while the window is open.

use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::{Cell, RefCell};
use std::collections::BTreeMap;
use std::sync::atomic::{AtomicBool, Ordering};

/// The counting allocator: forwards to [`System`], counting the armed threads' allocations.
pub struct CountingAllocator;

thread_local! {
    static ARMED: Cell<bool> = const { Cell::new(false) };
    static CAPTURE: Cell<bool> = const { Cell::new(false) };
    static IN_HOOK: Cell<bool> = const { Cell::new(false) };
    static COUNT: Cell<u64> = const { Cell::new(0) };
    static FIRST: RefCell<Option<String>> = const { RefCell::new(None) };
    static WATCHED: Cell<bool> = const { Cell::new(false) };
    static WINDOW_TRACES: RefCell<BTreeMap<String, u64>> = const { RefCell::new(BTreeMap::new()) };
}

/// Whether the window of [`watched`] threads is open.
static WINDOW_OPEN: AtomicBool = AtomicBool::new(false);

/// Counts one allocation of this thread if it is armed (and captures the first backtrace
/// if asked; the capture's own allocations are not counted).
fn note_allocation() {
    // `try_with`: the thread-locals may already be gone while a thread shuts down.
    let in_hook = IN_HOOK.try_with(Cell::get).unwrap_or(true);
    if in_hook {
        return;
    }
    if WINDOW_OPEN.load(Ordering::Relaxed) && WATCHED.try_with(Cell::get).unwrap_or(false) {
        IN_HOOK.with(|h| h.set(true));
        let trace = std::backtrace::Backtrace::force_capture().to_string();
        WINDOW_TRACES.with(|traces| *traces.borrow_mut().entry(trace).or_insert(0) += 1);
        IN_HOOK.with(|h| h.set(false));
    }
    if !ARMED.try_with(Cell::get).unwrap_or(false) {
        return;
    }
    IN_HOOK.with(|h| h.set(true));
    COUNT.with(|c| c.set(c.get() + 1));
    if CAPTURE.with(Cell::get) {
        FIRST.with(|first| {
            if first.borrow().is_none() {
                let trace = std::backtrace::Backtrace::force_capture().to_string();
                *first.borrow_mut() = Some(trace);
            }
        });
    }
    IN_HOOK.with(|h| h.set(false));
}

// SAFETY: every call is forwarded unchanged to the system allocator; counting touches only
// thread-locals and never allocates itself outside the guarded backtrace capture.
unsafe impl GlobalAlloc for CountingAllocator {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        note_allocation();
        // SAFETY: same contract as the caller's.
        unsafe { System.alloc(layout) }
    }

    unsafe fn alloc_zeroed(&self, layout: Layout) -> *mut u8 {
        note_allocation();
        // SAFETY: same contract as the caller's.
        unsafe { System.alloc_zeroed(layout) }
    }

    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        note_allocation();
        // SAFETY: same contract as the caller's.
        unsafe { System.realloc(ptr, layout, new_size) }
    }

    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        // SAFETY: same contract as the caller's.
        unsafe { System.dealloc(ptr, layout) }
    }
}

/// What [`counted`] saw.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct Allocations {
    /// Allocations of the calling thread inside the closure (nested counts excluded).
    pub count: u64,
    /// With `capture_first`: the backtrace of the first of them.
    pub first_backtrace: Option<String>,
}

impl Allocations {
    /// The first backtrace, or a note that none was captured (for assertion messages).
    pub fn where_first(&self) -> &str {
        self.first_backtrace
            .as_deref()
            .unwrap_or("(no backtrace captured)")
    }
}

/// Runs `f`, counting the allocations this thread makes meanwhile; with `capture_first`,
/// also the backtrace of the first one. Only meaningful in a binary whose global allocator
/// is [`CountingAllocator`] (otherwise the count stays 0: test the counter, see the tests).
pub fn counted<R>(capture_first: bool, f: impl FnOnce() -> R) -> (R, Allocations) {
    let saved = (
        ARMED.with(Cell::get),
        CAPTURE.with(Cell::get),
        COUNT.with(Cell::get),
        FIRST.with(|first| first.borrow_mut().take()),
    );
    COUNT.with(|c| c.set(0));
    CAPTURE.with(|c| c.set(capture_first));
    ARMED.with(|a| a.set(true));
    let result = f();
    ARMED.with(|a| a.set(false));
    let allocations = Allocations {
        count: COUNT.with(Cell::get),
        first_backtrace: FIRST.with(|first| first.borrow_mut().take()),
    };
    ARMED.with(|a| a.set(saved.0));
    CAPTURE.with(|c| c.set(saved.1));
    COUNT.with(|c| c.set(saved.2));
    FIRST.with(|first| *first.borrow_mut() = saved.3);
    (result, allocations)
}

/// Opens the window of the [`watched`] threads (from any thread).
pub fn open_window() {
    WINDOW_OPEN.store(true, Ordering::SeqCst);
}

/// Closes the window of the [`watched`] threads.
pub fn close_window() {
    WINDOW_OPEN.store(false, Ordering::SeqCst);
}

/// The allocations a [`watched`] thread made while the window was open.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct WindowAllocations {
    /// Each distinct backtrace with the number of allocations made there.
    pub traces: BTreeMap<String, u64>,
}

impl WindowAllocations {
    /// All allocations in the window.
    pub fn count(&self) -> u64 {
        self.traces.values().sum()
    }

    /// The allocations whose backtrace contains none of `allowed` (frame names), with
    /// their backtraces.
    pub fn outside(&self, allowed: &[&str]) -> Vec<(&str, u64)> {
        self.traces
            .iter()
            .filter(|(trace, _)| !allowed.iter().any(|frame| trace.contains(frame)))
            .map(|(trace, n)| (trace.as_str(), *n))
            .collect()
    }
}

/// Runs `f` on this thread, recording each allocation it makes while the window is open
/// ([`open_window`]) with its backtrace (slow: only for the allocations in the window).
pub fn watched<R>(f: impl FnOnce() -> R) -> (R, WindowAllocations) {
    WINDOW_TRACES.with(|traces| traces.borrow_mut().clear());
    WATCHED.with(|w| w.set(true));
    let result = f();
    WATCHED.with(|w| w.set(false));
    let traces = WINDOW_TRACES.with(|traces| std::mem::take(&mut *traces.borrow_mut()));
    (result, WindowAllocations { traces })
}
