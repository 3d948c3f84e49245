//! The sliding dog in the plant: free fly from neutral to the faces, then the face contact phase
//! simulated with the numerical engagement model (`physics::numerical::engage_trace`, eq 30–45),
//! a random initial relative position ξ ∈ [0, 2π/z) per attempt, and the result: engagement at the
//! moment the relative turning reaches the required turning (eq 21), or a permanent tooth-on-tooth.

use dogsync_base::rng::Rng;
use dogsync_physics::analytical::dphi_req;
use dogsync_physics::numerical::{engage_trace, Case, Duty, Options, Start, Trace};
use dogsync_physics::params::{Gear, Params, Rig};

/// What happened at one face contact.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct Contact {
    /// Time of face contact t1 (s) (plant clock).
    pub t1_s: f64,
    /// Attempt number of this shift (1 = first).
    pub attempt: u32,
    /// Mismatch speed Δω1 and chamber pressure p1 at face contact.
    pub dw1_rad_s: f64,
    /// Chamber pressure at face contact [Pa, absolute].
    pub p1_pa: f64,
    /// Solenoid duty during the contact phase.
    pub duty: f64,
    /// Model engagement probability at (Δω1, p1) (eq 24, 45).
    pub p_engage: f64,
    /// Random initial relative position ξ and the turning it requires (eq 19–21).
    pub xi_rad: f64,
    /// Turning ξ requires before the teeth enter the slots (rad) (eq 21).
    pub dphi_req_rad: f64,
    /// Largest relative turning after contact (rad) (eq 45).
    pub dphi_max_rad: f64,
    /// Engaged (teeth entered the slots) or permanent tooth-on-tooth.
    pub engaged: bool,
    /// Time from contact to engagement (or to the end of the contact simulation) (s).
    pub t_phase_s: f64,
    /// Mismatch at engagement Δω3 (0 for tooth-on-tooth).
    pub dw3_rad_s: f64,
    /// Post-engagement torsional peak (eq 1) (N m).
    pub torsional_peak_nm: f64,
    /// Speeds at the end of the contact phase (reduced to the gear wheel).
    pub w1_end_rad_s: f64,
    /// Sliding dog speed at the end of the contact phase (rad/s).
    pub w2_end_rad_s: f64,
    /// Chamber pressure at the end of the contact phase [Pa, absolute].
    pub p_end_pa: f64,
}

/// Peak of the post-engagement torsional vibration from energy conservation (eq 1):
/// ½ J_red Δω3² = ½ T²/c → T = |Δω3| sqrt(c J1 J2 / (J1 + J2)).
pub fn torsional_peak(j1: f64, j2: f64, c_nm_rad: f64, dw3: f64) -> f64 {
    dw3.abs() * (c_nm_rad * j1 * j2 / (j1 + j2)).sqrt()
}

/// Simulate one face contact (t1 onwards) and draw ξ. The trace is kept for the plant's outputs.
#[allow(clippy::too_many_arguments)]
pub fn contact(
    p: &Params,
    g: &Gear,
    rig: Rig,
    w2: f64,
    dw1: f64,
    p1: f64,
    duty: f64,
    t1_s: f64,
    attempt: u32,
    c_tors: f64,
    rng: &mut Rng,
) -> (Contact, Trace) {
    let case = Case {
        gear: *g,
        rig,
        w2_rad_s: w2.max(0.0),
        start: Start::T1,
        dw0_rad_s: dw1.max(-w2.max(0.0)),
        p0_pa: p1,
        duty: Duty::Const(duty.clamp(0.0, 1.0)),
    };
    let (out, tr) = engage_trace(p, &case, &Options::default());
    let xi = rng.range(0.0, p.pitch_rad());
    let req = dphi_req(p, xi);
    // first time the relative turning (max − min of θ1 − θ2 since t1) reaches the required turning
    let (mut lo, mut hi) = (0.0f64, 0.0f64);
    let mut hit = None;
    if req <= 0.0 {
        hit = Some(0);
    } else {
        for k in 0..tr.t_s.len() {
            lo = lo.min(tr.dtheta_rad[k]);
            hi = hi.max(tr.dtheta_rad[k]);
            if hi - lo >= req {
                hit = Some(k);
                break;
            }
        }
    }
    let t_of = |k: usize| {
        tr.t_s
            .get(k)
            .map_or(0.0, |t| t - tr.t_s.first().copied().unwrap_or(0.0))
    };
    let (j1, j2) = (p.j1(g), p.j2(g, rig));
    let c = match hit {
        Some(k) => {
            let dw3 = if k == 0 || tr.t_s.is_empty() {
                dw1
            } else {
                tr.w1_rad_s[k] - tr.w2_rad_s[k]
            };
            Contact {
                t1_s,
                attempt,
                dw1_rad_s: dw1,
                p1_pa: p1,
                duty,
                p_engage: out.p_engage,
                xi_rad: xi,
                dphi_req_rad: req,
                dphi_max_rad: out.dphi_max_rad,
                engaged: true,
                t_phase_s: t_of(k),
                dw3_rad_s: dw3,
                torsional_peak_nm: torsional_peak(j1, j2, c_tors, dw3),
                w1_end_rad_s: tr.w1_rad_s.get(k).copied().unwrap_or(w2 + dw1),
                w2_end_rad_s: tr.w2_rad_s.get(k).copied().unwrap_or(w2),
                p_end_pa: tr.p_pa.get(k).copied().unwrap_or(p1),
            }
        }
        None => Contact {
            t1_s,
            attempt,
            dw1_rad_s: dw1,
            p1_pa: p1,
            duty,
            p_engage: out.p_engage,
            xi_rad: xi,
            dphi_req_rad: req,
            dphi_max_rad: out.dphi_max_rad,
            engaged: false,
            t_phase_s: (out.t_stop_s - p.dog.t_fly_s).max(0.0),
            dw3_rad_s: 0.0,
            torsional_peak_nm: 0.0,
            w1_end_rad_s: out.w1_end_rad_s,
            w2_end_rad_s: out.w2_end_rad_s,
            p_end_pa: out.p_end_pa,
        },
    };
    (c, tr)
}

#[cfg(test)]
mod tests {
    use super::*;
    use dogsync_physics::analytical;

    #[test]
    fn eq_1_peak_is_proportional_to_the_mismatch() {
        let a = torsional_peak(2.0, 8.0, 1e4, 3.0);
        assert!((a - 3.0 * (1e4f64 * 1.6).sqrt()).abs() < 1e-9);
        assert!((torsional_peak(2.0, 8.0, 1e4, -6.0) - 2.0 * a).abs() < 1e-9);
    }

    #[test]
    fn engagement_frequency_follows_the_model_probability() {
        // bench, gear 5, no brake, Δω1 = 3.6 rad/s: analytical P = 0.651 (model.md); the numerical model
        // with losses is close. Over many random ξ the engaged fraction must match the model's P.
        let p = Params::thesis();
        let g = p.gear(5).unwrap();
        let mut rng = Rng::new(11);
        let n = 400;
        let (mut ok, mut p_model) = (0, 0.0);
        for _ in 0..n {
            let (c, _) = contact(
                &p,
                &g,
                Rig::Bench,
                0.0,
                3.6,
                p.pneumatics.p_amb_pa,
                0.0,
                0.0,
                1,
                1e4,
                &mut rng,
            );
            ok += c.engaged as usize;
            p_model = c.p_engage;
            if c.engaged {
                assert!(c.dw3_rad_s.abs() <= 3.6 + 1e-9 && c.torsional_peak_nm >= 0.0);
            }
        }
        let f = ok as f64 / n as f64;
        let half = 1.0 / (4.0 * n as f64 * (1.0 - 0.9)).sqrt();
        assert!((f - p_model).abs() < half, "engaged {f} vs model {p_model}");
        assert!((p_model - analytical::prob(&p, &g, Rig::Bench, 3.6)).abs() < 0.15);
    }

    #[test]
    fn certain_engagement_never_sticks_and_skipping_the_friction_phase_keeps_dw1() {
        let p = Params::thesis();
        let g = p.gear(1).unwrap();
        let mut rng = Rng::new(5);
        for _ in 0..50 {
            let (c, _) = contact(
                &p,
                &g,
                Rig::Vehicle,
                0.0,
                15.0,
                1.2e5,
                0.0,
                0.0,
                1,
                1e4,
                &mut rng,
            );
            assert!(c.engaged && c.p_engage >= 1.0);
            if c.dphi_req_rad == 0.0 {
                assert_eq!(c.dw3_rad_s, 15.0);
            } else {
                assert!(c.dw3_rad_s < 15.0);
            }
        }
    }
}
