//! Controller step time: p50 / p99 of `Controller::step` over the inputs of recorded closed-loop
//! shifts (launches and upshifts), for each algorithm, and the number of heap allocations made
//! inside `step` (must be 0: the gateway's 10 ms path may not allocate).
//!
//! Run: `cargo bench --bench sync_step`

use dogsync::sim::{self, Scenario};
use dogsync_physics::params::{Params, Rig};
use dogsync_sync::curves::{self, CurveSettings};
use dogsync_sync::{baselines, timing};
use std::alloc::{GlobalAlloc, Layout, System};
use std::sync::atomic::{AtomicU64, Ordering};

struct Counting;
static ALLOCS: AtomicU64 = AtomicU64::new(0);
unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, l: Layout) -> *mut u8 {
        ALLOCS.fetch_add(1, Ordering::Relaxed);
        unsafe { System.alloc(l) }
    }
    unsafe fn dealloc(&self, p: *mut u8, l: Layout) {
        unsafe { System.dealloc(p, l) }
    }
}
#[global_allocator]
static A: Counting = Counting;

fn main() {
    let p = Params::thesis();
    let lut = curves::generate(&p, &[Rig::Vehicle], &CurveSettings::thesis(&p), &|_, _| {})
        .expect("curves");
    // record the inputs of 40 mixed shifts in closed loop with the thesis controller
    let mut ctl = baselines::by_name("thesis", &p, &lut, Rig::Vehicle)
        .unwrap()
        .unwrap();
    let shifts = sim::scenario(&p, Scenario::Mixed, 40, 7);
    let rec = sim::record_inputs(&p, &mut *ctl, &shifts).expect("closed-loop recording");
    println!(
        "controller step over {} recorded cycles of 40 mixed shifts (vehicle):",
        rec.len()
    );
    for name in baselines::ALGORITHMS {
        let mut c = baselines::by_name(name, &p, &lut, Rig::Vehicle)
            .unwrap()
            .unwrap();
        let mut ns: Vec<f64> = Vec::with_capacity(rec.len() * 5);
        let a0 = ALLOCS.load(Ordering::Relaxed);
        let sink = timing::time_steps(&mut *c, &rec, 5, &mut ns);
        // `ns` was reserved up front, so every allocation counted here happened inside `step`
        let allocs = ALLOCS.load(Ordering::Relaxed) - a0;
        let q = timing::quantiles(&mut ns).expect("recorded cycles");
        println!(
            "  {name:9} p50 {:6.2} µs  p99 {:6.2} µs  max {:7.2} µs  heap allocations in step: {allocs}  (checksum {sink:.0})",
            q.p50 / 1000.0,
            q.p99 / 1000.0,
            q.max / 1000.0
        );
    }
}
