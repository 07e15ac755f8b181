//! The periods do not allocate: a counting global allocator around the plant's, the
//! controller's and the estimator's periods, run by the in-process loop (the state machines
//! the node processes run), after a warm-up.

use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;
use std::sync::atomic::{AtomicUsize, Ordering};

use hysteron_config::Input;
use hysteron_nodes::inprocess::Lockstep;

struct Counting;

thread_local! {
    // Only the test's own thread is watched: the harness's threads allocate when they please.
    static COUNTING: Cell<bool> = const { Cell::new(false) };
    // This thread's own count, for a test that runs beside the others.
    static OWN: Cell<usize> = const { Cell::new(0) };
}
static ALLOCS: AtomicUsize = AtomicUsize::new(0);

unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        if COUNTING.with(|c| c.get()) {
            ALLOCS.fetch_add(1, Ordering::Relaxed);
            OWN.with(|c| c.set(c.get() + 1));
        }
        unsafe { System.alloc(layout) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        unsafe { System.dealloc(ptr, layout) }
    }
    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        if COUNTING.with(|c| c.get()) {
            ALLOCS.fetch_add(1, Ordering::Relaxed);
            OWN.with(|c| c.set(c.get() + 1));
        }
        unsafe { System.realloc(ptr, layout, new_size) }
    }
}

#[global_allocator]
static GLOBAL: Counting = Counting;

#[test]
fn no_period_allocates() {
    let dir = std::path::PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../configs");
    for name in [
        "default",
        "l1_estimator",
        "pi_estimator",
        "mrac_sine",
        "fem_rod",
    ] {
        let sets = ["group.mode=lockstep".to_string()];
        let cfg = hysteron_config::load(&Input::File(dir.join(format!("{name}.toml"))), &sets)
            .unwrap()
            .config;
        let mut g = Lockstep::from_config(&cfg).unwrap();
        for _ in 0..200 {
            g.period().unwrap();
        }
        ALLOCS.store(0, Ordering::Relaxed);
        COUNTING.with(|c| c.set(true));
        let mut n = 0;
        while !g.done() && n < 500 {
            g.period().unwrap();
            n += 1;
        }
        COUNTING.with(|c| c.set(false));
        assert_eq!(n, 500, "{name}: run too short");
        assert_eq!(
            ALLOCS.load(Ordering::Relaxed),
            0,
            "{name}: a period allocated"
        );
    }
}

#[test]
fn the_wake_up_sizing_does_not_allocate() {
    use hysteron_base::wake::auto::{AutoWake, WINDOW};
    use hysteron_base::wake::{Found, WaitTrace};
    let period = 100_000u64;
    let mut w = AutoWake::new(period, None, None);
    let d0 = 1_000_000_000u64;
    OWN.with(|c| c.set(0));
    COUNTING.with(|c| c.set(true));
    // Several sizing windows of planned waits and observations, as the controller runs them.
    for k in 0..4 * WINDOW as u64 {
        let d = d0 + k * period;
        let (expected, _) = w.plan(d);
        let target = expected - w.lead_ns().max(0) as u64;
        let trace = WaitTrace {
            found: Found::Spinning,
            slept: Some((target, target + 3_000 + k % 7 * 500)),
        };
        w.observe(d, d, d + 5_000 + k % 11 * 300, trace, d + 6_000);
    }
    COUNTING.with(|c| c.set(false));
    assert!(w.report().windows >= 3);
    assert_eq!(OWN.with(|c| c.get()), 0, "the wake-up sizing allocated");
}
