//! The counter counts: allocations, reallocations, zeroed allocations, nesting, threads.

use std::hint::black_box;

use rsm_alloc_counter::{CountingAllocator, close_window, counted, open_window, watched};

#[global_allocator]
static ALLOCATOR: CountingAllocator = CountingAllocator;

#[test]
fn counts_each_kind_of_allocation() {
    let (_, seen) = counted(true, || {
        let mut v: Vec<u64> = Vec::with_capacity(black_box(4));
        v.extend(0..black_box(64));
        black_box(vec![0_u8; black_box(1 << 16)]);
        black_box(v)
    });
    // with_capacity, at least one growth (realloc), the zeroed vector.
    assert!(seen.count >= 3, "{seen:?}");
    assert!(
        seen.where_first()
            .contains("counts_each_kind_of_allocation")
    );
}

#[test]
fn nothing_is_nothing() {
    let (sum, seen) = counted(true, || (0..1000_u64).map(black_box).sum::<u64>());
    assert_eq!(sum, 499_500);
    assert_eq!(seen.count, 0);
    assert_eq!(seen.first_backtrace, None);
}

#[test]
fn nested_counts_are_separate() {
    let ((_, inner), outer) = counted(true, || {
        black_box(Box::new(black_box(1_u64)));
        let inner = counted(false, || black_box(Box::new(black_box(2_u64))));
        black_box(Box::new(black_box(3_u64)));
        inner
    });
    assert_eq!((outer.count, inner.count), (2, 1));
    assert_eq!(inner.first_backtrace, None);
}

/// A worker's allocations are not counted on the thread that spawned it, and the worker
/// counts its own: exactly its 100 boxes. A panic in the worker (an assertion failing there)
/// fails the test: it is re-raised on this thread, not dropped with the join result.
#[test]
fn other_threads_are_not_counted() {
    let (_, seen) = counted(false, || {
        std::thread::scope(|scope| {
            // The spawn itself allocates on this thread; the worker's allocations do not count.
            let worker = scope.spawn(|| {
                let (_, own) = counted(false, || {
                    for _ in 0..100 {
                        black_box(Box::new(black_box(0_u64)));
                    }
                });
                assert_eq!(own.count, 100, "the worker's own count");
                own.count
            });
            match worker.join() {
                Ok(count) => assert_eq!(count, 100),
                Err(panic) => std::panic::resume_unwind(panic),
            }
        });
    });
    assert!(seen.count < 100, "{seen:?}");
}

#[test]
fn a_watched_thread_records_its_allocations_in_the_window() {
    let (_, seen) = watched(|| {
        black_box(Box::new(black_box(1_u64)));
        open_window();
        black_box(Box::new(black_box(2_u64)));
        black_box(vec![black_box(3_u64); 3]);
        close_window();
        black_box(Box::new(black_box(4_u64)));
    });
    assert_eq!(seen.count(), 2, "{:?}", seen.traces.keys());
    assert!(
        seen.outside(&["a_watched_thread_records_its_allocations_in_the_window"])
            .is_empty()
    );
    assert_eq!(seen.outside(&["no_such_frame"]).len(), seen.traces.len());
}
