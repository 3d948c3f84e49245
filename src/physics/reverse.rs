//! Reverse-time model (thesis Section 3.2.2, eq 61–68): carry a (Δω, p) state of the input side without
//! face contact back in time under a given duty, t = 2 t_init − t_sim, dt = −dt_sim.

use crate::params::{Gear, Params, Rig};
use crate::physics::chamber::{self, Schedule};
use crate::physics::numerical::{propagate, Options};

/// Carry a state (Δω, p) at the end back over dt_s ≥ 0 with constant duty u: returns the earlier (Δω, p)
/// that leads to it under eq 30 (without face friction), 37–44 (eq 61–68).
///
/// Non-invertible ends are kept as the thesis' reverse integration keeps them: a stopped input (ω1 = 0)
/// stays stopped, and a chamber at an equilibrium of its duty (p = p_amb exhausting, p = p_sup loading)
/// stays there.
#[allow(clippy::too_many_arguments)]
pub fn carry_back(
    p: &Params,
    g: &Gear,
    rig: Rig,
    w2_rad_s: f64,
    dw: f64,
    p_pa: f64,
    u: f64,
    dt_s: f64,
    o: &Options,
) -> (f64, f64) {
    let dt = dt_s.max(0.0);
    let p_start = chamber::advance(&p.pneumatics, p_pa, u, -dt);
    let sched = Schedule::new(&p.pneumatics, p_start, &[(0.0, u)], dt.max(1e-3));
    // start at t = dt on the forward schedule and integrate backwards to 0
    let shifted = Shifted { dt };
    let (dw0, _) = shifted.run(p, g, rig, &sched, w2_rad_s, dw, o);
    (dw0, p_start)
}

struct Shifted {
    dt: f64,
}

impl Shifted {
    fn run(
        &self,
        p: &Params,
        g: &Gear,
        rig: Rig,
        sched: &Schedule,
        w2: f64,
        dw: f64,
        o: &Options,
    ) -> (f64, f64) {
        let back = sched.shifted(self.dt);
        propagate(p, g, rig, &back, w2, dw, -self.dt, o)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::physics::numerical::free_step;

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
                let (dw1, p1) = free_step(&p, &g, Rig::Bench, w2, dw, p0, u, dt, &o);
                assert!(dw1 < dw, "the input decelerates");
                let (dw0, p0b) = carry_back(&p, &g, Rig::Bench, w2, dw1, p1, u, dt, &o);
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
        let (dw0, p0) = carry_back(&p, &g, Rig::Vehicle, 2.0, 1.0, 2e5, 0.0, 0.1, &o);
        assert!(p0 > 2e5 && dw0 > 1.0);
        let (dw1, p1) = free_step(&p, &g, Rig::Vehicle, 2.0, dw0, p0, 0.0, 0.1, &o);
        assert!(
            (dw1 - 1.0).abs() < 1e-6 && (p1 - 2e5).abs() < 2.0,
            "{dw1} {p1}"
        );
        // without brake and losses nothing changes the input speed
        let (dw2, _) = carry_back(
            &p,
            &g,
            Rig::Vehicle,
            2.0,
            1.0,
            2e5,
            0.0,
            0.1,
            &Options::frictionless(),
        );
        assert!((dw2 - 1.0).abs() < 1e-12);
        // equilibrium ends stay (as the thesis' reverse integration)
        let (_, pa) = carry_back(
            &p,
            &g,
            Rig::Vehicle,
            2.0,
            1.0,
            p.pneumatics.p_amb_pa,
            0.0,
            0.1,
            &o,
        );
        assert_eq!(pa, p.pneumatics.p_amb_pa);
        let (dws, _) = carry_back(&p, &g, Rig::Vehicle, 2.0, -2.0, 3e5, 0.0, 0.1, &o);
        assert_eq!(dws, -2.0);
    }
}
