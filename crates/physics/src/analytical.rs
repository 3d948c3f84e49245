//! Analytical engagement model (thesis Section 2.2): from face contact t1 on, face friction is the only
//! torque; closed forms for the impact, the relative turning and the engagement probability.

use crate::params::{Gear, Params, Rig};
use std::f64::consts::PI;

/// Lowest engagement probability P_min = zΦ/(2π): the face friction phase is skipped (eq 2).
pub fn p_min(p: &Params) -> f64 {
    p.dog.z_teeth as f64 * p.dog.phi_backlash_rad / (2.0 * PI)
}

/// Mismatch speed magnitude after the face impact |Δω2| = max(0, |Δω1| − K m2 v1) (eq 12).
pub fn dw_after_impact(p: &Params, g: &Gear, rig: Rig, dw1_rad_s: f64) -> f64 {
    let k = p.k_factor(g, rig);
    (dw1_rad_s.abs() - k * p.dog.m2_kg * p.dog.v1_m_s).max(0.0)
}

/// Largest relative turning before the speeds equalise Δφ_max = Δω2² / (2 K F_act) (eq 17).
pub fn dphi_max(p: &Params, g: &Gear, rig: Rig, dw1_rad_s: f64) -> f64 {
    let k = p.k_factor(g, rig);
    dw_after_impact(p, g, rig, dw1_rad_s).powi(2) / (2.0 * k * p.dog.f_act_n)
}

/// Engagement probability P = min(1, P_min + z Δφ_max / 2π) as a function of the mismatch speed at face
/// contact (eq 12, 17, 24). Symmetric in the sign of Δω1.
pub fn prob(p: &Params, g: &Gear, rig: Rig, dw1_rad_s: f64) -> f64 {
    let z = p.dog.z_teeth as f64;
    (p_min(p) + z * dphi_max(p, g, rig, dw1_rad_s) / (2.0 * PI)).min(1.0)
}

/// Optimal (lowest always-engaging) mismatch speed Δω_opt = K m2 v1 + sqrt(2 (2π/z − Φ) K F_act) (eq 25).
pub fn dw_opt(p: &Params, g: &Gear, rig: Rig) -> f64 {
    let k = p.k_factor(g, rig);
    k * p.dog.m2_kg * p.dog.v1_m_s
        + (2.0 * (p.pitch_rad() - p.dog.phi_backlash_rad) * k * p.dog.f_act_n).sqrt()
}

/// Required relative turning for an initial relative position ξ ∈ [0, 2π/z):
/// 2π/z − Φ − ξ if ξ < 2π/z − Φ, else 0 (backlash gap: no face friction phase) (eq 19–21).
pub fn dphi_req(p: &Params, xi_rad: f64) -> f64 {
    let gap = p.pitch_rad() - p.dog.phi_backlash_rad;
    if xi_rad < gap {
        gap - xi_rad
    } else {
        0.0
    }
}

/// Mismatch speed at the engagement Δω3(ξ) with constant-deceleration kinematics (physics form of eq 26):
/// sgn(Δω1)·sqrt(Δω2² − 2 K F_act Δφ_req); Δω1 itself if ξ is in the backlash gap (no impact, no face
/// friction phase); `None` when the speeds equalise first (permanent tooth-on-tooth).
pub fn dw3(p: &Params, g: &Gear, rig: Rig, dw1_rad_s: f64, xi_rad: f64) -> Option<f64> {
    let req = dphi_req(p, xi_rad);
    if req == 0.0 {
        return Some(dw1_rad_s);
    }
    let k = p.k_factor(g, rig);
    let dw2 = dw_after_impact(p, g, rig, dw1_rad_s);
    let v = dw2 * dw2 - 2.0 * k * p.dog.f_act_n * req;
    // rounding tolerance: exactly at the optimum the mismatch is used up
    (v >= -1e-12 * dw2 * dw2).then(|| v.max(0.0).sqrt().copysign(dw1_rad_s))
}

/// The thesis' published Figure 22 form of eq 26: sgn(Δω1)·(Δω2 − sqrt(2 K F_act Δφ_req)); agrees with
/// [`dw3`] only at Δφ_req = 0 and where both reach zero. Kept for comparison.
pub fn dw3_published(p: &Params, g: &Gear, rig: Rig, dw1_rad_s: f64, xi_rad: f64) -> Option<f64> {
    let req = dphi_req(p, xi_rad);
    if req == 0.0 {
        return Some(dw1_rad_s);
    }
    let k = p.k_factor(g, rig);
    let dw2 = dw_after_impact(p, g, rig, dw1_rad_s);
    let v = dw2 - (2.0 * k * p.dog.f_act_n * req).sqrt();
    (v >= -1e-12 * dw2).then(|| v.max(0.0).copysign(dw1_rad_s))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn g(p: &Params, n: u8) -> Gear {
        p.gear(n).unwrap()
    }

    #[test]
    fn p_min_is_geometric_probability() {
        let p = Params::thesis();
        assert!((p_min(&p) - 0.1980).abs() < 5e-5, "{}", p_min(&p));
    }

    #[test]
    fn optimal_mismatch_speeds_on_the_bench() {
        let p = Params::thesis();
        for (n, want) in [(1, 3.476), (3, 3.884), (5, 4.784)] {
            let w = dw_opt(&p, &g(&p, n), Rig::Bench);
            assert!((w - want).abs() < 5e-4, "gear {n}: {w}");
            // P reaches exactly 1 at the optimum and is below 1 just under it
            assert!((prob(&p, &g(&p, n), Rig::Bench, w) - 1.0).abs() < 1e-9);
            assert!(prob(&p, &g(&p, n), Rig::Bench, w - 0.01) < 1.0);
        }
    }

    #[test]
    fn probability_at_3_6_gear_5_bench() {
        let p = Params::thesis();
        let v = prob(&p, &g(&p, 5), Rig::Bench, 3.6);
        assert!((v - 0.651).abs() < 5e-4, "{v}");
    }

    #[test]
    fn symmetric_monotone_bounded() {
        let p = Params::thesis();
        for n in 1..=12u8 {
            for rig in [Rig::Bench, Rig::Vehicle] {
                let gr = g(&p, n);
                let mut last = 0.0;
                for k in 0..400 {
                    let w = k as f64 * 0.025;
                    let a = prob(&p, &gr, rig, w);
                    assert_eq!(a, prob(&p, &gr, rig, -w), "symmetry");
                    assert!(a >= last - 1e-15 && (p_min(&p)..=1.0).contains(&a));
                    last = a;
                }
            }
        }
        // lower gear wheel inertia (gear 5) needs more mismatch speed; the vehicle less than the bench
        let b5 = dw_opt(&p, &g(&p, 5), Rig::Bench);
        assert!(dw_opt(&p, &g(&p, 1), Rig::Bench) < b5);
        assert!(dw_opt(&p, &g(&p, 5), Rig::Vehicle) < b5);
    }

    #[test]
    fn dw3_constant_deceleration_kinematics() {
        let p = Params::thesis();
        let gr = g(&p, 5);
        let w_opt = dw_opt(&p, &gr, Rig::Bench);
        // at the optimum, the largest required turning uses up exactly all of the mismatch speed
        let v = dw3(&p, &gr, Rig::Bench, w_opt, 0.0).unwrap();
        assert!(v.abs() < 1e-6, "{v}");
        // below the optimum, small ξ means tooth-on-tooth
        assert!(dw3(&p, &gr, Rig::Bench, 3.0, 0.0).is_none());
        // energy: Δω3² = Δω2² − 2KF Δφ_req, compare against a direct time-stepped constant deceleration
        let k = p.k_factor(&gr, Rig::Bench);
        let dec = k * p.dog.f_act_n;
        let (mut w, mut phi, dt) = (dw_after_impact(&p, &gr, Rig::Bench, 6.0), 0.0, 1e-7);
        let req = dphi_req(&p, 0.05);
        while phi < req {
            phi += w * dt - 0.5 * dec * dt * dt;
            w -= dec * dt;
        }
        let v = dw3(&p, &gr, Rig::Bench, 6.0, 0.05).unwrap();
        assert!((v - w).abs() < 1e-4, "{v} vs {w}");
        // the published form differs in between and agrees at the ends
        let pubv = dw3_published(&p, &gr, Rig::Bench, 6.0, 0.05).unwrap();
        assert!((pubv - v).abs() > 0.1);
        assert_eq!(dw3_published(&p, &gr, Rig::Bench, 6.0, 0.19), Some(6.0));
        assert_eq!(dw3(&p, &gr, Rig::Bench, -6.0, 0.19), Some(-6.0));
        assert!(dw3(&p, &gr, Rig::Bench, -6.0, 0.05).unwrap() < 0.0);
    }
}
