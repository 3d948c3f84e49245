//! Controller step timing shared by `benches/sync_step.rs` and `dogsync bench`: a recorded input
//! trace is replayed through [`Controller::step`], each call timed on its own.
//!
//! Reads the wall clock (it measures), so it is a benchmark helper, never part of the 10 ms path.

use super::{Controller, SyncInputs};
use std::hint::black_box;
use std::time::{Duration, Instant};

/// Replay `rec` through `ctl` `reps` times (each repetition 1000 s later on the controller's clock)
/// and push the duration of every `step` (ns) onto `ns`. Returns the sum of the duties (a checksum
/// that keeps the calls from being optimized away). Allocates nothing itself when `ns` has room for
/// `rec.len() · reps` more values, so an allocation counter read around it counts `step`'s own.
pub fn time_steps(
    ctl: &mut dyn Controller,
    rec: &[(Duration, SyncInputs)],
    reps: usize,
    ns: &mut Vec<f64>,
) -> f64 {
    ns.reserve(rec.len() * reps);
    let mut sum = 0.0;
    for rep in 0..reps {
        let off = Duration::from_secs(1000 * rep as u64);
        for (t, i) in rec {
            let s = Instant::now();
            let o = black_box(ctl.step(*t + off, black_box(i)));
            ns.push(s.elapsed().as_nanos() as f64);
            sum += o.duty;
        }
    }
    sum
}

/// Median, 99th percentile and maximum of step times (ns).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Quantiles {
    /// Median step time (ns).
    pub p50: f64,
    /// 99th percentile step time (ns).
    pub p99: f64,
    /// Longest step time (ns).
    pub max: f64,
}

/// The quantiles of `ns` (sorted in place; the value at rank ⌊f·n⌋). `None` when `ns` is empty.
pub fn quantiles(ns: &mut [f64]) -> Option<Quantiles> {
    if ns.is_empty() {
        return None;
    }
    ns.sort_unstable_by(f64::total_cmp);
    let q = |f: f64| ns[((f * ns.len() as f64) as usize).min(ns.len() - 1)];
    Some(Quantiles {
        p50: q(0.5),
        p99: q(0.99),
        max: ns[ns.len() - 1],
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::SyncOutputs;

    /// Records the times it is stepped at and answers with duty = the call count.
    struct Probe(Vec<Duration>);
    impl Controller for Probe {
        fn name(&self) -> &'static str {
            "probe"
        }
        fn step(&mut self, now: Duration, _: &SyncInputs) -> SyncOutputs {
            self.0.push(now);
            SyncOutputs {
                duty: self.0.len() as f64,
                ..Default::default()
            }
        }
    }

    #[test]
    fn every_recorded_cycle_is_stepped_once_per_repetition_on_a_running_clock() {
        let rec: Vec<(Duration, SyncInputs)> = (0..7)
            .map(|k| (Duration::from_millis(10 * k), SyncInputs::default()))
            .collect();
        let mut probe = Probe(Vec::new());
        let mut ns = Vec::new();
        let sum = time_steps(&mut probe, &rec, 3, &mut ns);
        assert_eq!(ns.len(), 21);
        assert_eq!(probe.0.len(), 21);
        assert!(probe.0.windows(2).all(|w| w[1] > w[0]), "{:?}", probe.0);
        assert_eq!(probe.0[7], Duration::from_secs(1000));
        assert_eq!(probe.0[20], Duration::from_millis(2_000_060));
        assert_eq!(sum, (1..=21).sum::<usize>() as f64);
        assert!(ns.iter().all(|&x| x >= 0.0 && x.is_finite()));
    }

    #[test]
    fn quantiles_by_rank() {
        let mut v: Vec<f64> = (1..=200).rev().map(f64::from).collect();
        let q = quantiles(&mut v).unwrap();
        assert_eq!((q.p50, q.p99, q.max), (101.0, 199.0, 200.0));
        assert_eq!(quantiles(&mut []), None);
    }
}
