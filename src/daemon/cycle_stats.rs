//! Cycle statistics of a periodic loop: period jitter and step time, as fixed-size histograms so that
//! recording a cycle never allocates. The shell measures the times; this only counts them.

/// Histogram resolution.
pub(crate) const BIN_S: f64 = 1e-6;
/// Number of bins (values above the last bin are counted in it; the exact maximum is kept apart).
pub(crate) const BINS: usize = 20_000;

/// A fixed-resolution histogram of durations (1 µs bins up to 20 ms).
#[derive(Debug, Clone)]
pub struct Histogram {
    bins: Box<[u32; BINS]>,
    n: u64,
    sum_s: f64,
    max_s: f64,
}

impl Default for Histogram {
    fn default() -> Self {
        Self {
            bins: Box::new([0; BINS]),
            n: 0,
            sum_s: 0.0,
            max_s: 0.0,
        }
    }
}

impl Histogram {
    /// Count one duration (negative or non-finite values count as zero).
    pub fn record(&mut self, s: f64) {
        let s = if s.is_finite() && s > 0.0 { s } else { 0.0 };
        let k = ((s / BIN_S) as usize).min(BINS - 1);
        self.bins[k] = self.bins[k].saturating_add(1);
        self.n += 1;
        self.sum_s += s;
        if s > self.max_s {
            self.max_s = s;
        }
    }

    /// Durations counted.
    pub fn count(&self) -> u64 {
        self.n
    }

    pub(crate) fn max_s(&self) -> f64 {
        self.max_s
    }

    /// Mean of the durations counted (s; 0 when none).
    pub fn mean_s(&self) -> f64 {
        if self.n == 0 {
            0.0
        } else {
            self.sum_s / self.n as f64
        }
    }

    /// The q-quantile (0..=1), as the upper edge of its bin, never above the recorded maximum.
    pub(crate) fn quantile_s(&self, q: f64) -> f64 {
        if self.n == 0 {
            return 0.0;
        }
        let rank = ((q.clamp(0.0, 1.0) * self.n as f64).ceil() as u64).max(1);
        let mut acc = 0u64;
        for (k, &c) in self.bins.iter().enumerate() {
            acc += c as u64;
            if acc >= rank {
                if k == BINS - 1 {
                    return self.max_s;
                }
                return ((k + 1) as f64 * BIN_S).min(self.max_s);
            }
        }
        self.max_s
    }

    pub(crate) fn reset(&mut self) {
        self.bins.fill(0);
        self.n = 0;
        self.sum_s = 0.0;
        self.max_s = 0.0;
    }
}

/// Summary of one statistics interval.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct CycleReport {
    /// Cycles run in the interval.
    pub cycles: u64,
    /// Cycles that started more than one nominal period late.
    pub overruns: u64,
    /// Mean period between cycle starts (s).
    pub period_mean_s: f64,
    /// |actual period − nominal period|.
    pub jitter_p99_s: f64,
    /// Largest period jitter (s).
    pub jitter_max_s: f64,
    /// Median step time, the core's work in one cycle (s).
    pub step_p50_s: f64,
    /// 99th-percentile step time (s).
    pub step_p99_s: f64,
    /// Longest step time (s).
    pub step_max_s: f64,
}

/// Period jitter and step time of a loop with a nominal period.
#[derive(Debug, Clone)]
pub(crate) struct CycleStats {
    nominal_s: f64,
    jitter: Histogram,
    step: Histogram,
    period_sum_s: f64,
    periods: u64,
    overruns: u64,
}

impl CycleStats {
    pub fn new(nominal_s: f64) -> Self {
        Self {
            nominal_s,
            jitter: Histogram::default(),
            step: Histogram::default(),
            period_sum_s: 0.0,
            periods: 0,
            overruns: 0,
        }
    }

    /// One cycle: the time since the previous cycle started (None for the first) and its step time.
    pub fn record(&mut self, period_s: Option<f64>, step_s: f64) {
        if let Some(p) = period_s {
            self.jitter.record((p - self.nominal_s).abs());
            self.period_sum_s += p;
            self.periods += 1;
            if p > 2.0 * self.nominal_s {
                self.overruns += 1;
            }
        }
        self.step.record(step_s);
    }

    /// The interval's summary; the counters restart.
    pub(crate) fn take_report(&mut self) -> CycleReport {
        let r = CycleReport {
            cycles: self.step.count(),
            overruns: self.overruns,
            period_mean_s: if self.periods == 0 {
                0.0
            } else {
                self.period_sum_s / self.periods as f64
            },
            jitter_p99_s: self.jitter.quantile_s(0.99),
            jitter_max_s: self.jitter.max_s(),
            step_p50_s: self.step.quantile_s(0.5),
            step_p99_s: self.step.quantile_s(0.99),
            step_max_s: self.step.max_s(),
        };
        self.jitter.reset();
        self.step.reset();
        self.period_sum_s = 0.0;
        self.periods = 0;
        self.overruns = 0;
        r
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn quantiles_of_a_known_distribution() {
        let mut h = Histogram::default();
        // 1..=1000 µs, uniform: p50 = 500 µs, p99 = 990 µs, max = 1000 µs.
        for k in 1..=1000 {
            h.record(k as f64 * 1e-6 - 0.5e-6);
        }
        assert_eq!(h.count(), 1000);
        assert!(
            (h.quantile_s(0.5) - 500e-6).abs() < 1.01e-6,
            "{}",
            h.quantile_s(0.5)
        );
        assert!(
            (h.quantile_s(0.99) - 990e-6).abs() < 1.01e-6,
            "{}",
            h.quantile_s(0.99)
        );
        assert!((h.max_s() - 999.5e-6).abs() < 1e-12);
        assert!((h.mean_s() - 500e-6).abs() < 1e-9);
    }

    #[test]
    fn overflow_keeps_exact_maximum() {
        let mut h = Histogram::default();
        h.record(0.5);
        h.record(f64::NAN);
        assert_eq!(h.count(), 2);
        assert_eq!(h.max_s(), 0.5);
        assert_eq!(h.quantile_s(1.0), 0.5);
    }

    #[test]
    fn cycle_report_jitter_and_overruns() {
        let mut c = CycleStats::new(0.010);
        c.record(None, 5e-6);
        for k in 0..199 {
            // periods alternate 9.9 / 10.1 ms, one late cycle at 25 ms
            let p = if k == 50 {
                0.025
            } else if k % 2 == 0 {
                0.0099
            } else {
                0.0101
            };
            c.record(Some(p), 10e-6);
        }
        let r = c.take_report();
        assert_eq!(r.cycles, 200);
        assert_eq!(r.overruns, 1);
        assert!((r.jitter_max_s - 0.015).abs() < 1e-9);
        assert!(r.jitter_p99_s <= 101e-6 + 1e-9, "{}", r.jitter_p99_s);
        assert!((r.step_p50_s - 10e-6).abs() < 1.01e-6);
        assert_eq!(c.take_report().cycles, 0);
    }
}
