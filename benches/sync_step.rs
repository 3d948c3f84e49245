//! Controller step time: p50 / p99 of `Controller::step` over the inputs of recorded closed-loop
//! shifts (launches and upshifts), for each algorithm, and the number of heap allocations made
//! inside `step` (must be 0: the gateway's 10 ms path may not allocate).
//!
//! Run: `cargo bench --bench sync_step`

use dogsync::params::{Params, Rig};
use dogsync::plant::{to_sync_inputs, Initial, Plant, PlantConfig, PlantInputs};
use dogsync::sim::{self, Kind, Scenario};
use dogsync::sync::curves::{self, CurveSettings};
use dogsync::sync::{baselines, SyncInputs, SyncOutputs};
use std::alloc::{GlobalAlloc, Layout, System};
use std::sync::atomic::{AtomicU64, Ordering};
use std::time::Instant;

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
    let mut rec: Vec<(f64, SyncInputs)> = Vec::new();
    let mut ctl = baselines::by_name("thesis", &p, &lut, Rig::Vehicle)
        .unwrap()
        .unwrap();
    let mut t0 = 0.0;
    for s in sim::scenario(&p, Scenario::Mixed, 40, 7) {
        let init = match s.kind {
            Kind::Launch => Initial::Neutral {
                gear_positions: s.to,
                w_os_rad_s: 0.0,
            },
            Kind::Upshift => Initial::InGear {
                gear: s.from,
                w_os_rad_s: s.w_os_rad_s,
            },
        };
        let mut pl = Plant::new(
            &p,
            PlantConfig {
                seed: s.seed,
                ..Default::default()
            },
            init,
        )
        .unwrap();
        let mut out = SyncOutputs::default();
        for k in 0..300 {
            let now = t0 + k as f64 * sim::CYCLE_S;
            let req = if k >= 50 { s.to } else { s.from };
            let po = pl.step(
                now,
                &PlantInputs {
                    duty: out.duty,
                    dog_enable: out.dog_enable,
                    requested_gear: req,
                },
            );
            let si = to_sync_inputs(&po);
            out = ctl.step(now, &si);
            rec.push((now, si));
        }
        t0 += 300.0 * sim::CYCLE_S;
    }
    println!(
        "controller step over {} recorded cycles of 40 mixed shifts (vehicle):",
        rec.len()
    );
    for name in baselines::ALGORITHMS {
        let mut c = baselines::by_name(name, &p, &lut, Rig::Vehicle)
            .unwrap()
            .unwrap();
        let mut ns: Vec<f64> = Vec::with_capacity(rec.len() * 5);
        let mut sink = 0.0;
        let a0 = ALLOCS.load(Ordering::Relaxed);
        for rep in 0..5 {
            let off = rep as f64 * 1000.0;
            for (t, i) in &rec {
                let s = Instant::now();
                let o = c.step(t + off, i);
                let e = s.elapsed();
                sink += o.duty;
                ns.push(e.as_nanos() as f64);
            }
        }
        // `ns` was reserved up front, so every allocation counted here happened inside `step`
        let allocs = ALLOCS.load(Ordering::Relaxed) - a0;
        ns.sort_by(|a, b| a.total_cmp(b));
        let q = |f: f64| ns[((f * ns.len() as f64) as usize).min(ns.len() - 1)] / 1000.0;
        println!(
            "  {name:9} p50 {:6.2} µs  p99 {:6.2} µs  max {:7.2} µs  heap allocations in step: {allocs}  (checksum {sink:.0})",
            q(0.5),
            q(0.99),
            ns[ns.len() - 1] / 1000.0
        );
    }
}
