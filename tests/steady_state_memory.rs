//! The update's memory in the steady state, counted by a global allocator that sees every
//! allocation of this test binary (it holds one test, so nothing else allocates meanwhile).
//!
//! After warm-up, every update of every benchmark workload must give back all it allocates:
//! the live heap after each further update is what it was after the warm-up, to the byte. A
//! cache that keeps what it is handed (dfdx's allocation cache grew a 50 000-update run to
//! 24 GiB, docs/performance.md) or a buffer pool that grows fails this. The allocations per
//! update are printed (`--nocapture`): the update is not allocation-free yet.

use ipl::bench::WORKLOADS;
use std::alloc::{GlobalAlloc, Layout, System};
use std::sync::atomic::{AtomicIsize, AtomicUsize, Ordering};

struct Counting;

static LIVE_BYTES: AtomicIsize = AtomicIsize::new(0);
static ALLOCATIONS: AtomicUsize = AtomicUsize::new(0);

// SAFETY: every call is forwarded to the system allocator with the caller's arguments; the
// counters are only arithmetic beside it.
unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        ALLOCATIONS.fetch_add(1, Ordering::Relaxed);
        LIVE_BYTES.fetch_add(layout.size() as isize, Ordering::Relaxed);
        System.alloc(layout)
    }

    unsafe fn alloc_zeroed(&self, layout: Layout) -> *mut u8 {
        ALLOCATIONS.fetch_add(1, Ordering::Relaxed);
        LIVE_BYTES.fetch_add(layout.size() as isize, Ordering::Relaxed);
        System.alloc_zeroed(layout)
    }

    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        LIVE_BYTES.fetch_sub(layout.size() as isize, Ordering::Relaxed);
        System.dealloc(ptr, layout)
    }

    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        ALLOCATIONS.fetch_add(1, Ordering::Relaxed);
        LIVE_BYTES.fetch_add(
            new_size as isize - layout.size() as isize,
            Ordering::Relaxed,
        );
        System.realloc(ptr, layout, new_size)
    }
}

#[global_allocator]
static COUNTING: Counting = Counting;

#[test]
fn after_warm_up_every_update_gives_back_all_it_allocates() {
    const WARM_UP: usize = 2;
    const MEASURED: usize = 3;
    for w in WORKLOADS {
        let mut agent = w.agent(1).unwrap();
        let batches = w.batches(2, 2).unwrap();
        for b in batches.iter().cycle().take(WARM_UP) {
            agent.update(b).unwrap();
        }
        // allocated before the measurement, which would count it
        let mut counts = Vec::with_capacity(MEASURED);
        let live = LIVE_BYTES.load(Ordering::Relaxed);
        for b in batches.iter().cycle().take(MEASURED) {
            let before = ALLOCATIONS.load(Ordering::Relaxed);
            agent.update(b).unwrap();
            counts.push(ALLOCATIONS.load(Ordering::Relaxed) - before);
            let grown = LIVE_BYTES.load(Ordering::Relaxed) - live;
            assert_eq!(grown, 0, "{}: the live heap grew by {grown} bytes", w.name);
        }
        println!("{}: allocations per update {counts:?}", w.name);
        assert!(
            counts.windows(2).all(|c| c[0] == c[1]),
            "{}: the allocations per update changed: {counts:?}",
            w.name
        );
    }
}
