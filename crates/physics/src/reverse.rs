//! Reverse-time model (thesis Section 3.2.2, eq 61–68): carry a (Δω, p) state of the input side without
//! face contact back in time under a given duty, t = 2 t_init − t_sim, dt = −dt_sim.

use crate::chamber::{self, Schedule};
use crate::numerical::FreeFly;

impl FreeFly<'_> {
    /// Carry a state (Δω, p) at the end back over dt_s ≥ 0 with constant duty u: returns the earlier
    /// (Δω, p) that leads to it under eq 30 (without face friction), 37–44 (eq 61–68: t = 2 t_init − t_sim,
    /// dt = −dt_sim).
    ///
    /// Non-invertible ends are kept as the thesis' reverse integration keeps them: a stopped input
    /// (ω1 = 0) stays stopped, and a chamber at an equilibrium of its duty (p = p_amb exhausting,
    /// p = p_sup loading) stays there.
    pub fn carry_back(&self, dw: f64, p_pa: f64, u: f64, dt_s: f64) -> (f64, f64) {
        let dt = dt_s.max(0.0);
        let p_start = chamber::advance(&self.p.pneumatics, p_pa, u, -dt);
        let sched = Schedule::new(&self.p.pneumatics, p_start, &[(0.0, u)], dt.max(1e-3));
        // start at t = dt on the forward schedule and integrate backwards to 0
        let (dw0, _) = self.propagate(&sched.shifted(dt), dw, -dt);
        (dw0, p_start)
    }
}

#[cfg(test)]
mod tests {
    use crate::numerical::{FreeFly, Options};
    use crate::params::{Params, Rig};

    #[test]
    fn reverse_after_forward_is_identity() {
        let p = Params::thesis();
        let o = Options::default();
        for n in [1u8, 5, 9] {
            let g = p.gear(n).unwrap();
            for (w2, dw, p0, u, dt) in [
                (10.0, 40.0, 6e5, 0.0, 0.1),
                (0.0, 60.0, 1.2e5, 1.0, 0.05),
                (5.0, 30.0, 3e5, 0.5, 0.08),
                (20.0, 15.0, 1.04e5, 0.0, 0.1),
            ] {
                let ff = FreeFly {
                    p: &p,
                    g: &g,
                    rig: Rig::Bench,
                    w2_rad_s: w2,
                    o: &o,
                };
                let (dw1, p1) = ff.step(dw, p0, u, dt);
                assert!(dw1 < dw, "the input decelerates");
                let (dw0, p0b) = ff.carry_back(dw1, p1, u, dt);
                assert!(
                    (dw0 - dw).abs() < 1e-6,
                    "gear {n}: dw {dw} -> {dw1} -> {dw0}"
                );
                assert!((p0b - p0).abs() < 2.0, "gear {n}: p {p0} -> {p1} -> {p0b}");
            }
        }
    }

    #[test]
    fn forward_after_reverse_is_identity_and_brake_decelerates() {
        let p = Params::thesis();
        let o = Options::default();
        let g = p.gear(3).unwrap();
        let ff = FreeFly {
            p: &p,
            g: &g,
            rig: Rig::Vehicle,
            w2_rad_s: 2.0,
            o: &o,
        };
        let (dw0, p0) = ff.carry_back(1.0, 2e5, 0.0, 0.1);
        assert!(p0 > 2e5 && dw0 > 1.0);
        let (dw1, p1) = ff.step(dw0, p0, 0.0, 0.1);
        assert!(
            (dw1 - 1.0).abs() < 1e-6 && (p1 - 2e5).abs() < 2.0,
            "{dw1} {p1}"
        );
        // without brake and losses nothing changes the input speed
        let free = Options::frictionless();
        let (dw2, _) = FreeFly { o: &free, ..ff }.carry_back(1.0, 2e5, 0.0, 0.1);
        assert!((dw2 - 1.0).abs() < 1e-12);
        // equilibrium ends stay (as the thesis' reverse integration)
        let (_, pa) = ff.carry_back(1.0, p.pneumatics.p_amb_pa, 0.0, 0.1);
        assert_eq!(pa, p.pneumatics.p_amb_pa);
        let (dws, _) = ff.carry_back(-2.0, 3e5, 0.0, 0.1);
        assert_eq!(dws, -2.0);
        // a negative time span is no time at all, in both directions
        assert_eq!(ff.step(1.0, 2e5, 0.0, -0.1), ff.step(1.0, 2e5, 0.0, 0.0));
        assert_eq!(ff.carry_back(1.0, 2e5, 0.0, -0.1).0, 1.0);
    }
}
