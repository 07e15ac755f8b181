//! `Estimator::update` allocates nothing (the contract's periodic-path rule): a counting
//! global allocator watches a window of updates for each kernel and mode.
mod common;
use common::*;
use estimator::{EstimateKind, Estimator, EstimatorConfig};
use plant::actuator::HysteresisActuator;
use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;
use std::sync::atomic::{AtomicU64, Ordering};

struct Counting;
thread_local! {
    // Only the test's own thread is watched: the harness's threads allocate when they please.
    static COUNTING: Cell<bool> = const { Cell::new(false) };
}
static ALLOCATIONS: AtomicU64 = AtomicU64::new(0);

unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        if COUNTING.with(|c| c.get()) {
            ALLOCATIONS.fetch_add(1, Ordering::Relaxed);
        }
        unsafe { System.alloc(layout) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        unsafe { System.dealloc(ptr, layout) }
    }
    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        if COUNTING.with(|c| c.get()) {
            ALLOCATIONS.fetch_add(1, Ordering::Relaxed);
        }
        unsafe { System.realloc(ptr, layout, new_size) }
    }
}

#[global_allocator]
static GLOBAL: Counting = Counting;

#[test]
fn update_does_not_allocate() {
    for kernel in ["relaxation_free", "boundary"] {
        for kind in [EstimateKind::Coefficients, EstimateKind::Joint] {
            let mut truth =
                HysteresisActuator::new(&galerkin(kernel, &[0.6, 0.1, 0.3], 3, 1, 4)).unwrap();
            let cfg = EstimatorConfig {
                gain: 1.0,
                estimate: kind,
                model: Some(galerkin(kernel, &[0.2, 0.5, 0.3], 3, 1, 4)),
                ..Default::default()
            };
            let mut est = Estimator::new(&cfg, None).unwrap();
            let mut input = TurningPoints::new(1, 1.8e6);
            let fields: Vec<f64> = (0..2000).map(|_| input.next_field()).collect();
            let outputs: Vec<f64> = fields
                .iter()
                .map(|&v| truth.forward(v, 1e-3).unwrap())
                .collect();
            let mut published = 0u64;
            ALLOCATIONS.store(0, Ordering::SeqCst);
            COUNTING.with(|c| c.set(true));
            for (v, u) in fields.iter().zip(&outputs) {
                if est.update(*v, *u, 1e-3).is_some() {
                    published += 1;
                }
            }
            est.update(f64::NAN, 0.0, 1e-3);
            est.update(0.0, f64::NAN, 1e-3);
            COUNTING.with(|c| c.set(false));
            assert!(published > 0);
            assert_eq!(ALLOCATIONS.load(Ordering::SeqCst), 0, "{kernel} {kind:?}");
        }
    }
}
