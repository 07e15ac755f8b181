//! `step` and `track` do not allocate: a counting global allocator around every law's
//! periods (periods 500–999 in tracking mode with the swap's export/import before each, as a
//! shadow candidate runs them).

mod common;

use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;
use std::sync::atomic::{AtomicUsize, Ordering};

use controllers::{build, Applied, ControllerKind, Observation, OpenLoopInput};

struct Counting;

thread_local! {
    // Only the test's own thread is watched: the harness's threads allocate when they please.
    static COUNTING: Cell<bool> = const { Cell::new(false) };
}
static ALLOCS: AtomicUsize = AtomicUsize::new(0);

unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        if COUNTING.with(|c| c.get()) {
            ALLOCS.fetch_add(1, Ordering::Relaxed);
        }
        unsafe { System.alloc(layout) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        unsafe { System.dealloc(ptr, layout) }
    }
    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        if COUNTING.with(|c| c.get()) {
            ALLOCS.fetch_add(1, Ordering::Relaxed);
        }
        unsafe { System.realloc(ptr, layout, new_size) }
    }
}

#[global_allocator]
static GLOBAL: Counting = Counting;

#[test]
fn no_law_allocates_in_step() {
    let mut cases = Vec::new();
    for name in ["mrac_sine", "l1_cos", "l1_third_order", "backstepping"] {
        cases.push(common::load(name));
    }
    let mut pi = common::load("mrac_sine");
    pi.controller.kind = ControllerKind::Pi;
    cases.push(pi);
    let mut ol = common::load("mrac_sine");
    ol.controller.kind = ControllerKind::OpenLoop;
    ol.controller.open_loop.input = OpenLoopInput::Inverse;
    cases.push(ol);
    let mut bs = common::load("backstepping");
    bs.controller.backstepping.algebraic_loop = controllers::config::AlgebraicLoop::PreviousInput;
    cases.push(bs);
    for s in &cases {
        let dt = 1.0 / s.rate_hz;
        let mut law = build(&s.controller, dt, &s.reference).unwrap();
        let mut state = vec![0.0; law.state_len()];
        ALLOCS.store(0, Ordering::SeqCst);
        COUNTING.with(|c| c.set(true));
        for k in 0..2000u64 {
            let t = k as f64 * dt;
            let r = s.reference.value(t);
            let obs = Observation {
                seq: k,
                t,
                r,
                y: 0.5 * (t).sin(),
                ydot: 0.5 * (t).cos(),
                u_measured: f64::NAN,
            };
            if (500..1000).contains(&k) {
                law.export_state(&mut state);
                law.import_state(&state).unwrap();
                let applied = Applied {
                    v: 1.0e5 * (3.0 * t).sin(),
                    u_d: if k % 2 == 0 { f64::NAN } else { 0.5 },
                };
                law.track(&obs, &applied);
                continue;
            }
            let c = law.step(&obs);
            std::hint::black_box(c);
            if k == 1000 {
                law.export_state(&mut state);
                law.import_state(&state).unwrap();
            }
        }
        COUNTING.with(|c| c.set(false));
        let n = ALLOCS.load(Ordering::SeqCst);
        assert_eq!(
            n, 0,
            "{} ({:?}) allocated {n} times in 2000 steps",
            s.name, s.controller.kind
        );
    }
    // the counter does see an allocation
    ALLOCS.store(0, Ordering::SeqCst);
    COUNTING.with(|c| c.set(true));
    std::hint::black_box(vec![1u8; 16]);
    COUNTING.with(|c| c.set(false));
    assert!(ALLOCS.load(Ordering::SeqCst) >= 1);
}
