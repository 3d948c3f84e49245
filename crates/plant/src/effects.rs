//! Hidden physical effects of the closed-loop plant: the same extensions of the thesis model the bench
//! generator ([`super::bench`]) can switch on, for the plant that `sim`, the in-process closed loop and
//! the plant daemon step every 10 ms. Switched in [`super::PlantConfig::effects`]; nothing in
//! `dogsync_diagnose` reads them.
//!
//! With an effect on, the free input side and the chamber are integrated on sub-steps of 0.1 ms (Heun;
//! the thermal chamber with explicit 10 µs flow steps and an exact wall heat-exchange relaxation), the
//! valve follows the command after its dead time, and the sensors' first-order lags are carried on the
//! same sub-steps. With every effect off the plant keeps its exact `physics::numerical::FreeFly::step` path.

use super::bench::HiddenEffects;
use dogsync_physics::params::Pneumatics;
use dogsync_physics::pneumatics::psi;

/// Sub-step of the effect integration (s).
const H_MAX_S: f64 = 1e-4;

/// The effects resolved to numbers (0 = absent).
#[derive(Debug, Clone, PartialEq)]
pub struct Fx {
    pub dead_load_s: f64,
    pub dead_exh_s: f64,
    pub preload_dp_pa: f64,
    pub quad_c_nms2: f64,
    pub tau_p_s: f64,
    pub tau_w_s: f64,
    pub leak_area_m2: f64,
    pub sup_dp_pa: f64,
    pub thermal_tau_s: Option<f64>,
    pub out_torque_nm: f64,
    pub ripple_nm: f64,
    pub ripple_per_rev: f64,
}

impl Fx {
    pub fn new(e: &HiddenEffects) -> Self {
        Fx {
            dead_load_s: e.valve_dead_time.as_ref().map_or(0.0, |x| x.load_s),
            dead_exh_s: e.valve_dead_time.as_ref().map_or(0.0, |x| x.exhaust_s),
            preload_dp_pa: e.spring_preload.as_ref().map_or(0.0, |x| x.dp_pa),
            quad_c_nms2: e.quadratic_drag.as_ref().map_or(0.0, |x| x.c_nms2),
            tau_p_s: e.pressure_sensor_lag.as_ref().map_or(0.0, |x| x.tau_s),
            tau_w_s: e.speed_sensor_lag.as_ref().map_or(0.0, |x| x.tau_s),
            leak_area_m2: e.chamber_leak.as_ref().map_or(0.0, |x| x.area_m2),
            sup_dp_pa: e.supply_pressure_offset.as_ref().map_or(0.0, |x| x.dp_pa),
            thermal_tau_s: e.thermal_chamber.as_ref().map(|x| x.tau_s.max(1e-6)),
            out_torque_nm: e.output_shaft_load.as_ref().map_or(0.0, |x| x.torque_nm),
            ripple_nm: e
                .countershaft_ripple
                .as_ref()
                .map_or(0.0, |x| x.amplitude_nm),
            ripple_per_rev: e.countershaft_ripple.as_ref().map_or(0.0, |x| x.per_rev),
        }
    }
}

/// Loss and brake constants of the input side, reduced to the countershaft.
#[derive(Debug, Clone, Copy)]
pub struct InputSide {
    /// J_cs,red of the split in use (kg m²).
    pub j: f64,
    pub a_nm: f64,
    pub b_nms_rad: f64,
    pub c_csb_nm_pa: f64,
}

/// State the effects carry between steps.
#[derive(Debug, Clone)]
pub struct FxState {
    /// Valve position changes as the valve sees them: (time, duty), time ordered.
    valve: Vec<(f64, f64)>,
    /// Chamber gas temperature (K) (thermal chamber).
    pub temp_k: f64,
    /// Sensor-side lag states: pressure (Pa), countershaft speed (rad/s), output shaft speed (rad/s).
    pub p_meas: f64,
    pub wcs_meas: f64,
    pub wos_meas: f64,
    /// Countershaft angle (rad) (ripple).
    pub theta: f64,
}

/// First-order lag over one step with the input going linearly from x0 to x1 (exact).
#[inline]
pub fn lag(y: f64, x0: f64, x1: f64, tau: f64, h: f64) -> f64 {
    if tau <= 0.0 || h <= 0.0 {
        return x1;
    }
    let e = (-h / tau).exp();
    x1 + (y - x0) * e - (x1 - x0) * tau / h * (1.0 - e)
}

impl FxState {
    pub fn new(t_sup_k: f64, p: f64, w_cs: f64, w_os: f64) -> Self {
        FxState {
            valve: vec![(f64::NEG_INFINITY, 0.0)],
            temp_k: t_sup_k,
            p_meas: p,
            wcs_meas: w_cs,
            wos_meas: w_os,
            theta: 0.0,
        }
    }

    /// The command `u` is in force from `t` on: the valve follows after the dead time of its direction.
    pub fn command(&mut self, fx: &Fx, t: f64, u: f64) {
        let last = self.valve.last().map_or(0.0, |x| x.1);
        if (u - last).abs() <= 1e-12 {
            return;
        }
        let delay = if u > last {
            fx.dead_load_s
        } else {
            fx.dead_exh_s
        };
        let te = t + delay;
        // a later command cannot take effect before an earlier one already scheduled
        let te = self.valve.last().map_or(te, |x| te.max(x.0));
        self.valve.push((te, u));
        // keep only what can still matter (the entry in force before `t` and later ones)
        let k = self.valve.partition_point(|x| x.0 <= t);
        if k > 1 {
            self.valve.drain(..k - 1);
        }
    }

    /// Mean valve position over [ta, tb].
    fn u_mean(&self, ta: f64, tb: f64) -> f64 {
        let k = self.valve.partition_point(|x| x.0 <= ta).max(1) - 1;
        let mut acc = 0.0;
        let mut t = ta;
        let mut i = k;
        while i + 1 < self.valve.len() && self.valve[i + 1].0 < tb {
            let tn = self.valve[i + 1].0.max(t);
            acc += self.valve[i].1 * (tn - t);
            t = tn;
            i += 1;
        }
        acc += self.valve[i].1 * (tb - t);
        acc / (tb - ta)
    }

    /// Advance the chamber (and, when `free`, the countershaft speed) over [t, t + dt] with the effects,
    /// on sub-steps of at most 0.1 ms; the sensor lags follow on the same sub-steps. `w_os` is only lagged
    /// (its own dynamics are the caller's). Eq 37, 38 (+ preload, quadratic drag, ripple), 39–44 (+ leak,
    /// supply offset, dead time, energy balance).
    #[allow(clippy::too_many_arguments)]
    pub fn advance(
        &mut self,
        fx: &Fx,
        pn: &Pneumatics,
        side: &InputSide,
        free: bool,
        t: f64,
        dt: f64,
        w_cs: &mut f64,
        p: &mut f64,
        w_os: (f64, f64),
    ) {
        if dt <= 0.0 {
            return;
        }
        let n = (dt / H_MAX_S).ceil().max(1.0) as usize;
        let h = dt / n as f64;
        let p_amb = pn.p_amb_pa;
        let p_sup = pn.p_sup_pa + fx.sup_dp_pa;
        let (kappa, r_gas, v, t_sup) = (pn.kappa, pn.r_gas_j_kgk, pn.v_csb_m3, pn.t_sup_k);
        let k_iso = r_gas * t_sup / v;
        for s in 0..n {
            let ta = t + s as f64 * h;
            let u = self.u_mean(ta, ta + h);
            let (p0, w0) = (*p, *w_cs);
            let theta = self.theta;
            let mech = |w: f64, pr: f64| -> f64 {
                if !free || w <= 0.0 {
                    return 0.0;
                }
                let tcsb = side.c_csb_nm_pa * (pr - p_amb - fx.preload_dp_pa).max(0.0);
                let ripple = fx.ripple_nm * (fx.ripple_per_rev * theta).sin();
                -(side.a_nm + side.b_nms_rad * w + fx.quad_c_nms2 * w * w + tcsb + ripple) / side.j
            };
            let flows = |pr: f64, temp: f64| -> (f64, f64) {
                let th = if fx.thermal_tau_s.is_some() {
                    (t_sup / temp).sqrt()
                } else {
                    1.0
                };
                let m_load = u * pn.a_load_m2 * p_sup * psi(pn, pr / p_sup);
                let m_out = if pr > p_amb {
                    ((1.0 - u) * pn.a_exh_m2 + fx.leak_area_m2) * pr * psi(pn, p_amb / pr) * th
                } else {
                    0.0
                };
                (m_load, m_out)
            };
            match fx.thermal_tau_s {
                None => {
                    let (l1, o1) = flows(*p, t_sup);
                    let (dw1, dp1) = (mech(*w_cs, *p), k_iso * (l1 - o1));
                    let (we, pe) = ((*w_cs + h * dw1).max(0.0), *p + h * dp1);
                    let (l2, o2) = flows(pe, t_sup);
                    let (dw2, dp2) = (mech(we, pe), k_iso * (l2 - o2));
                    *w_cs = (*w_cs + 0.5 * h * (dw1 + dw2)).max(0.0);
                    *p += 0.5 * h * (dp1 + dp2);
                }
                Some(tau) => {
                    let sub = 10;
                    let hs = h / sub as f64;
                    for _ in 0..sub {
                        *w_cs = (*w_cs + hs * mech(*w_cs, *p)).max(0.0);
                        let pr = *p;
                        let (m_load, m_out) = flows(pr, self.temp_k);
                        let m = pr * v / (r_gas * self.temp_k);
                        let dp = kappa * r_gas / v * (t_sup * m_load - self.temp_k * m_out);
                        let p_new = pr + hs * dp;
                        let m_new = (m + hs * (m_load - m_out)).max(1e-12);
                        let temp_adi = p_new * v / (m_new * r_gas);
                        let temp_new = t_sup + (temp_adi - t_sup) * (-hs / tau).exp();
                        *p = p_new * temp_new / temp_adi;
                        self.temp_k = temp_new;
                    }
                }
            }
            *p = p.max(1000.0);
            self.theta += h * *w_cs;
            self.p_meas = lag(self.p_meas, p0, *p, fx.tau_p_s, h);
            self.wcs_meas = lag(self.wcs_meas, w0, *w_cs, fx.tau_w_s, h);
            let f0 = s as f64 / n as f64;
            let f1 = (s + 1) as f64 / n as f64;
            let (wo0, wo1) = (
                w_os.0 + (w_os.1 - w_os.0) * f0,
                w_os.0 + (w_os.1 - w_os.0) * f1,
            );
            self.wos_meas = lag(self.wos_meas, wo0, wo1, fx.tau_w_s, h);
        }
    }

    /// Sensor lags over a step in which the plant's state moved from (`w_cs0`, `p0`, `w_os0`) to
    /// (`w_cs1`, `p1`, `w_os1`) by other means (face contact, engaged gear): linear in between.
    #[allow(clippy::too_many_arguments)]
    pub fn follow(
        &mut self,
        fx: &Fx,
        dt: f64,
        w_cs0: f64,
        w_cs1: f64,
        p0: f64,
        p1: f64,
        w_os0: f64,
        w_os1: f64,
    ) {
        self.p_meas = lag(self.p_meas, p0, p1, fx.tau_p_s, dt);
        self.wcs_meas = lag(self.wcs_meas, w_cs0, w_cs1, fx.tau_w_s, dt);
        self.wos_meas = lag(self.wos_meas, w_os0, w_os1, fx.tau_w_s, dt);
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use dogsync_physics::numerical::{FreeFly, Options};
    use dogsync_physics::params::Params;

    #[test]
    fn with_no_effect_the_sub_stepped_input_side_matches_the_exact_free_fly() {
        // the effect integrator with everything off must be the plant's exact free fly (eq 30, 37–44)
        let p = Params::thesis();
        let g = p.gear(1).unwrap();
        let side = InputSide {
            j: p.j_cs_red(&g),
            a_nm: p.losses.a_nm,
            b_nms_rad: p.losses.b_nms_rad,
            c_csb_nm_pa: p.losses.c_csb_nm_pa,
        };
        let fx = Fx::new(&HiddenEffects::default());
        let mut st = FxState::new(p.pneumatics.t_sup_k, p.pneumatics.p_amb_pa, 60.0, 0.0);
        let (mut w, mut pr) = (60.0, p.pneumatics.p_amb_pa);
        let (mut w_ref, mut p_ref) = (60.0, p.pneumatics.p_amb_pa);
        let o = Options::default();
        for k in 0..40 {
            let u = if (5..20).contains(&k) { 1.0 } else { 0.0 };
            let t = k as f64 * 0.01;
            st.command(&fx, t, u);
            st.advance(
                &fx,
                &p.pneumatics,
                &side,
                true,
                t,
                0.01,
                &mut w,
                &mut pr,
                (0.0, 0.0),
            );
            let (dw, p2) = FreeFly {
                p: &p,
                g: &g,
                rig: dogsync_physics::params::Rig::Bench,
                w2_rad_s: 0.0,
                o: &o,
            }
            .step(w_ref / g.i_ma, p_ref, u, 0.01);
            w_ref = dw * g.i_ma;
            p_ref = p2;
            assert!((w - w_ref).abs() < 2e-3, "t = {t}: {w} vs {w_ref}");
            assert!((pr - p_ref).abs() < 200.0, "t = {t}: {pr} vs {p_ref}");
        }
        assert!(w < 45.0, "the brake acted: {w}");
    }

    #[test]
    fn dead_time_delays_the_valve_and_leak_lowers_the_load_plateau() {
        let p = Params::thesis();
        let side = InputSide {
            j: 0.3,
            a_nm: 0.0,
            b_nms_rad: 0.0,
            c_csb_nm_pa: 0.0,
        };
        let run = |e: HiddenEffects, until: f64| {
            let fx = Fx::new(&e);
            let mut st = FxState::new(p.pneumatics.t_sup_k, p.pneumatics.p_amb_pa, 0.0, 0.0);
            let (mut w, mut pr) = (0.0, p.pneumatics.p_amb_pa);
            st.command(&fx, 0.0, 1.0);
            st.advance(
                &fx,
                &p.pneumatics,
                &side,
                false,
                0.0,
                until,
                &mut w,
                &mut pr,
                (0.0, 0.0),
            );
            pr
        };
        let dead = HiddenEffects {
            valve_dead_time: Some(super::super::bench::ValveDeadTime {
                load_s: 0.004,
                exhaust_s: 0.0,
            }),
            ..HiddenEffects::default()
        };
        // with 4 ms dead time the pressure at 4 ms is still ambient, and at 14 ms it is the one at 10 ms
        assert!((run(dead.clone(), 0.004) - p.pneumatics.p_amb_pa).abs() < 1.0);
        let a = run(HiddenEffects::default(), 0.010);
        let b = run(dead, 0.014);
        assert!((a - b).abs() < 50.0, "{a} vs {b}");
        let leak = HiddenEffects {
            chamber_leak: Some(super::super::bench::Leak { area_m2: 5e-5 }),
            ..HiddenEffects::default()
        };
        let plateau = run(leak, 1.0);
        let tight = run(HiddenEffects::default(), 1.0);
        // without a leak the chamber reaches the supply; the leak's outflow holds it ≈ 2.4 kPa below
        assert!(tight > p.pneumatics.p_sup_pa - 100.0, "{tight}");
        assert!(
            plateau < tight - 1500.0 && plateau > tight - 4000.0,
            "{plateau} vs {tight}"
        );
    }
}
