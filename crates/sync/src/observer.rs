//! Brake chamber pressure observer: integrates (39)–(44) every control cycle from the commanded duty.
//!
//! Series gearboxes have no chamber pressure sensor, so the synchronizer works on the estimate p̂ only.
//! A bench sensor, when fitted, is compared against the estimate (residual) and never fed back.

use dogsync_physics::params::Pneumatics;
use dogsync_physics::pneumatics::dpdt;

/// Number of RK4 sub-steps per control cycle (10 ms → 2.5 ms sub-steps).
const SUBSTEPS: usize = 4;

/// Open-loop pressure estimator of the countershaft brake chamber (eq 39–44).
#[derive(Debug, Clone)]
pub struct PressureObserver {
    pn: Pneumatics,
    p_hat_pa: f64,
    /// Last residual p_sensor − p̂ (bench only), for logging and the CAN status.
    last_residual_pa: Option<f64>,
    max_abs_residual_pa: f64,
}

impl PressureObserver {
    /// Start at ambient pressure (the chamber is exhausted when the TCU starts).
    pub fn new(pn: &Pneumatics) -> Self {
        Self {
            pn: pn.clone(),
            p_hat_pa: pn.p_amb_pa,
            last_residual_pa: None,
            max_abs_residual_pa: 0.0,
        }
    }

    /// Current estimate p̂ (Pa).
    pub fn p_hat_pa(&self) -> f64 {
        self.p_hat_pa
    }

    /// Integrate ṗ = R T / V · (u ṁ_load + (1 − u) ṁ_exh) (eq 39, 44) over `dt_s` with the duty `u`
    /// that was applied during that interval; returns the new estimate. RK4, clamped to [p_amb, p_sup].
    pub fn step(&mut self, dt_s: f64, u: f64) -> f64 {
        let u = if u.is_finite() {
            u.clamp(0.0, 1.0)
        } else {
            0.0
        };
        if !(dt_s.is_finite() && dt_s > 0.0) {
            return self.p_hat_pa;
        }
        let (lo, hi) = (self.pn.p_amb_pa, self.pn.p_sup_pa);
        let h = dt_s / SUBSTEPS as f64;
        let mut p = self.p_hat_pa;
        let f = |x: f64| dpdt(&self.pn, x.clamp(lo, hi), u);
        for _ in 0..SUBSTEPS {
            let k1 = f(p);
            let k2 = f(p + 0.5 * h * k1);
            let k3 = f(p + 0.5 * h * k2);
            let k4 = f(p + h * k3);
            p = (p + h / 6.0 * (k1 + 2.0 * k2 + 2.0 * k3 + k4)).clamp(lo, hi);
        }
        self.p_hat_pa = p;
        p
    }

    /// Predicted p̂ after `dt_s` more at duty `u`, without changing the estimate (no allocation).
    pub fn predict(&self, dt_s: f64, u: f64) -> f64 {
        let mut o = PressureObserver {
            pn: self.pn.clone(),
            p_hat_pa: self.p_hat_pa,
            last_residual_pa: None,
            max_abs_residual_pa: 0.0,
        };
        o.step(dt_s, u)
    }

    /// Compare with a bench sensor reading (never used for control). Returns p_sensor − p̂.
    pub fn compare(&mut self, p_sensor_pa: Option<f64>) -> Option<f64> {
        let r = p_sensor_pa
            .filter(|x| x.is_finite())
            .map(|s| s - self.p_hat_pa);
        if let Some(r) = r {
            self.max_abs_residual_pa = self.max_abs_residual_pa.max(r.abs());
        }
        self.last_residual_pa = r;
        r
    }

    /// Last residual against the bench sensor, if one is fitted.
    pub fn last_residual_pa(&self) -> Option<f64> {
        self.last_residual_pa
    }

    /// Largest |p_sensor − p̂| seen so far.
    pub fn max_abs_residual_pa(&self) -> f64 {
        self.max_abs_residual_pa
    }

    /// Reset to ambient (e.g. after a long stop, or when the TCU restarts).
    pub fn reset(&mut self) {
        self.p_hat_pa = self.pn.p_amb_pa;
        self.last_residual_pa = None;
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use dogsync_physics::params::Params;

    /// Fine explicit Euler reference of eq 39–44.
    fn reference(pn: &Pneumatics, mut p: f64, u: f64, t: f64) -> f64 {
        let dt = 1e-6;
        for _ in 0..(t / dt).round() as usize {
            p = (p + dt * dpdt(pn, p, u)).clamp(pn.p_amb_pa, pn.p_sup_pa);
        }
        p
    }

    #[test]
    fn tracks_fine_reference_over_load_and_exhaust_at_10ms() {
        let prm = Params::thesis();
        let pn = &prm.pneumatics;
        let mut o = PressureObserver::new(pn);
        let mut p_ref = pn.p_amb_pa;
        // 80 ms load, then 300 ms exhaust, compared every 10 ms cycle
        for k in 0..38 {
            let u = if k < 8 { 1.0 } else { 0.0 };
            let est = o.step(0.010, u);
            p_ref = reference(pn, p_ref, u, 0.010);
            assert!(
                (est - p_ref).abs() < 2.0e3,
                "cycle {k}: observer {est} Pa vs reference {p_ref} Pa"
            );
        }
    }

    #[test]
    fn load_reaches_5_bar_in_about_50_ms_and_stays_below_supply() {
        let prm = Params::thesis();
        let mut o = PressureObserver::new(&prm.pneumatics);
        let mut n = 0;
        while o.p_hat_pa() < 5e5 {
            o.step(0.010, 1.0);
            n += 1;
            assert!(n < 100);
        }
        assert!((4..=7).contains(&n), "{n} cycles");
        for _ in 0..200 {
            o.step(0.010, 1.0);
        }
        let p = o.p_hat_pa();
        assert!(p <= prm.pneumatics.p_sup_pa && p > 0.99 * prm.pneumatics.p_sup_pa);
        // exhaust 7 -> 2 bar in about 0.15 s (model.md)
        let mut o2 = o.clone();
        while o2.p_hat_pa() > 7e5 {
            o2.step(0.001, 0.0);
        }
        let mut t = 0.0;
        while o2.p_hat_pa() > 2e5 {
            o2.step(0.001, 0.0);
            t += 0.001;
        }
        assert!((0.10..0.22).contains(&t), "7->2 bar in {t} s");
    }

    #[test]
    fn sensor_is_compared_never_used() {
        let prm = Params::thesis();
        let mut a = PressureObserver::new(&prm.pneumatics);
        let mut b = PressureObserver::new(&prm.pneumatics);
        for k in 0..20 {
            let u = (k % 3) as f64 / 2.0;
            a.step(0.01, u);
            b.step(0.01, u);
            let r = a.compare(Some(8e5));
            assert_eq!(a.p_hat_pa(), b.p_hat_pa(), "sensor changed the estimate");
            assert!((r.unwrap() - (8e5 - a.p_hat_pa())).abs() < 1e-9);
        }
        assert!(a.max_abs_residual_pa() > 0.0);
        assert_eq!(a.compare(None), None);
    }
}
