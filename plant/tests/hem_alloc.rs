//! The periodic calls (forward, inverse by every method, export/import, coefficient updates,
//! regressor) never allocate: a counting global allocator watches this thread.

mod hem_common;

use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;

use hem_common::*;
use plant::hem::DensityParams;
use plant::*;

struct Counting;

thread_local! {
    static ALLOCATIONS: Cell<usize> = const { Cell::new(0) };
}

unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        ALLOCATIONS.with(|a| a.set(a.get() + 1));
        // SAFETY: forwarded unchanged to the system allocator.
        unsafe { System.alloc(layout) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        // SAFETY: forwarded unchanged to the system allocator.
        unsafe { System.dealloc(ptr, layout) }
    }
    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        ALLOCATIONS.with(|a| a.set(a.get() + 1));
        // SAFETY: forwarded unchanged to the system allocator.
        unsafe { System.realloc(ptr, layout, new_size) }
    }
}

#[global_allocator]
static GLOBAL: Counting = Counting;

fn allocations() -> usize {
    ALLOCATIONS.with(|a| a.get())
}

fn galerkin(kernel: KernelKind) -> ActuatorParams {
    let mut p = table(kernel, 6, 2);
    p.density = DensityParams::Galerkin {
        coercive_mean: 1.05e5,
        coercive_shape: 0.3018,
        interaction_variance: 2.1924e11,
        coercive_spread: 0.5,
        interaction_spread: 0.5,
        coercive_basis: 2,
        interaction_basis: 2,
        coefficients: None,
    };
    if kernel == KernelKind::Thermal {
        p.thermal = thermal(4, 2, 2e-5, 1e-6).thermal;
    }
    p
}

#[test]
fn periodic_calls_do_not_allocate() {
    for p in [
        table(KernelKind::RelaxationFree, 16, 2),
        table(KernelKind::Boundary, 16, 2),
        thermal(8, 2, 2e-5, 1e-6),
        // a wide well spread: the Newton inverse's vector sweeps (anchor and Taylor iterates)
        thermal(8, 2, 0.05 * 0.045, 1e-5),
        galerkin(KernelKind::RelaxationFree),
        galerkin(KernelKind::Boundary),
        galerkin(KernelKind::Thermal),
    ] {
        let mut h = Hem::new(&p).unwrap();
        let mut a = HysteresisActuator::new(&p).unwrap();
        let mut state = vec![0.0; h.state_len()];
        let mut regressor = vec![0.0; h.galerkin_len()];
        let coefficients = vec![0.3; h.galerkin_len()];
        let natural = InverseMethod::default_for(p.kernel);
        let before = allocations();
        for k in 0..300 {
            let s = (k as f64 * 0.05).sin();
            h.forward(1.6e6 * s, DT).unwrap();
            h.inverse(0.03 * s, DT, natural).unwrap();
            h.inverse(-0.02 * s, DT, InverseMethod::Step { field_step: 2e4 })
                .unwrap();
            h.inverse(1.0, DT, natural).unwrap(); // saturated
            a.inverse(0.01 * s, DT, natural).unwrap();
            a.forward(-1e6 * s, DT).unwrap();
            assert!(h.forward(f64::NAN, DT).is_err());
            h.export_state(&mut state);
            h.import_state(&state).unwrap();
            h.saturation_bounds(DT).unwrap();
            if h.galerkin_len() > 0 {
                h.galerkin_regressor(&mut regressor);
                h.set_galerkin_coefficients(&coefficients).unwrap();
            }
        }
        assert_eq!(
            allocations(),
            before,
            "{:?} allocated in the periodic path",
            p.kernel
        );
    }
}
