// The counting allocator is the one place unsafe code is needed: GlobalAlloc is an unsafe trait.
#![allow(unsafe_code)]
//! The controller's runtime step allocates nothing: a counting global allocator around 1000 steps of
//! profile lookup, (11a), and each inner loop. (A binary of its own, for its global allocator.)

use std::alloc::{GlobalAlloc, Layout, System};
use std::f64::consts::PI;
use std::sync::atomic::{AtomicUsize, Ordering};

use vr_drive::control::design::{min_voltage, SlpOptions};
use vr_drive::control::drive::{
    DeadbeatFlux, FluxObserver, HysteresisCurrent, InnerLoop, LoopInput, PhaseCommand, PiCurrent,
    PredictiveSlidingMode, SlidingModeCurrent,
};
use vr_drive::control::{current_set_points, FeedforwardStrategy, ProfileTable, TableFeedforward};

struct Counting;
static ALLOCATIONS: AtomicUsize = AtomicUsize::new(0);

unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        ALLOCATIONS.fetch_add(1, Ordering::SeqCst);
        unsafe { System.alloc(layout) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        unsafe { System.dealloc(ptr, layout) }
    }
}

#[global_allocator]
static GLOBAL: Counting = Counting;

#[test]
fn controller_step_does_not_allocate() {
    let motor = vr_drive::rs1410::rs1410();
    let profile = min_voltage(&motor, 170.0, 2.0 * PI, 180, &SlpOptions::default()).expect("profile");
    let ff = TableFeedforward::new("min-voltage", ProfileTable::new(profile).expect("table"));
    let mut loops: Vec<Box<dyn InnerLoop>> = vec![
        Box::new(SlidingModeCurrent::new(50_000.0)),
        Box::new(PredictiveSlidingMode::new(50_000.0)),
        Box::new(HysteresisCurrent::new(50_000.0, 0.05)),
        Box::new(PiCurrent::new(25_000.0, 300.0, 2e5)),
        Box::new(DeadbeatFlux::new(25_000.0, FluxObserver::Model)),
    ];
    // The drive prepares each loop for its phase count when a run starts.
    for l in loops.iter_mut() {
        l.prepare(3);
    }
    let (mut flux, mut next, mut iref) = ([0.0; 3], [0.0; 3], [0.0; 3]);
    let mut cmds = [PhaseCommand::Level(0.0); 3];
    let measured = [3.0, 4.0, 10.0];
    let before = ALLOCATIONS.load(Ordering::SeqCst);
    for k in 0..1000 {
        let x = k as f64 * 6.0e-5;
        ff.flux_set_points(150.0, x, PI, &mut flux);
        ff.flux_set_points(150.0, x + PI * 4e-5, PI, &mut next);
        current_set_points(&motor, x, &flux, &mut iref);
        let u = LoopInput {
            estimate: &motor,
            t: k as f64 * 4e-5,
            x,
            speed: PI,
            current_a: &measured,
            delayed: false,
            pending_v: &[0.0; 3],
            flux_ref_after_next: &next,
            flux_ref: &flux,
            flux_ref_next: &next,
            current_ref: &iref,
            applied_v: &[0.0; 3],
            bus_voltage_v: 300.0,
        };
        for l in loops.iter_mut() {
            l.step(&u, &mut cmds);
        }
    }
    let after = ALLOCATIONS.load(Ordering::SeqCst);
    assert_eq!(after - before, 0, "the step allocated");
    assert!(cmds.iter().all(|c| matches!(c, PhaseCommand::Pwm(v) if v.is_finite())));
}
