//! Prior-art countershaft brake algorithms (thesis 1.6) behind the same [`Policy`] frame as the
//! thesis algorithm, so all four see identical inputs and the same observer, selector and aborts.
//!
//! Each targets a rectangular mismatch window at face contact ("synchronized state 1", Figures
//! 41–42), calibrated outside the uncertain zone at supply pressure and stored in the look-up table:
//! not moving `[max Δω1 border, +2 rad/s]`, moving `[lowest zone point − 3 rad/s, lowest zone point]`
//! of the slowest moving window. Prior art has one window per gear and vehicle state.

use super::lut::{Lut, PriorArtWindow};
use super::synchronizer::{Ctx, Decision, Policy, SyncMode, SyncPhase, Synchronizer};
use super::SyncError;
use dogsync_physics::params::{Params, Rig};

fn window<'a>(c: &Ctx<'a>) -> &'a PriorArtWindow {
    match c.mode {
        SyncMode::Moving => &c.curves.moving_prior_art,
        _ => &c.curves.not_moving.prior_art,
    }
}

/// Speed-gradient estimate of the mismatch from the last few cycles (a fixed ring, no allocation).
#[derive(Debug, Clone, Default)]
struct Gradient {
    t: [f64; 4],
    dw: [f64; 4],
    n: usize,
    k: usize,
    max_abs: f64,
}

impl Gradient {
    fn reset(&mut self) {
        *self = Self::default();
    }
    fn push(&mut self, t: f64, dw: f64) {
        self.t[self.k] = t;
        self.dw[self.k] = dw;
        self.k = (self.k + 1) % 4;
        self.n = (self.n + 1).min(4);
        if let Some(g) = self.slope() {
            self.max_abs = self.max_abs.max(g.abs());
        }
    }
    /// d(Δω)/dt over the ring (rad/s²).
    fn slope(&self) -> Option<f64> {
        if self.n < 2 {
            return None;
        }
        let newest = (self.k + 3) % 4;
        let oldest = if self.n < 4 { 0 } else { self.k };
        let dt = self.t[newest] - self.t[oldest];
        (dt > 1e-6).then(|| (self.dw[newest] - self.dw[oldest]) / dt)
    }
    /// Predicted time until Δω reaches `target` at the current gradient (∞ if not approaching).
    fn time_to(&self, dw: f64, target: f64) -> f64 {
        match self.slope() {
            _ if dw <= target => 0.0,
            Some(g) if g < -1e-6 => (dw - target) / -g,
            _ => f64::INFINITY,
        }
    }
}

/// Fixed mismatch window: brake at full until Δω enters the enable window, then exhaust and enable.
#[derive(Debug, Clone, Default)]
pub struct WindowPolicy {
    released: bool,
}

impl Policy for WindowPolicy {
    fn name(&self) -> &'static str {
        "window"
    }
    fn start(&mut self, _c: &Ctx) {
        self.released = false;
    }
    fn decide(&mut self, c: &Ctx, _phase: SyncPhase) -> Decision {
        let w = window(c);
        if c.dw_rad_s <= w.dw0_enable_rad_s {
            self.released = true;
        }
        Decision {
            duty: if self.released { 0.0 } else { 1.0 },
            enable: self.released && c.stages_ready,
            phase: if self.released {
                SyncPhase::Exhausting
            } else {
                SyncPhase::Loading
            },
            t_sync_s: None,
        }
    }
}

/// Speed-gradient prediction \[31\]: brake at full; start the dog when the predicted time to the
/// window centre is not longer than the dog's actuation time; the brake stays on until the window.
#[derive(Debug, Clone, Default)]
pub struct GradientPolicy {
    grad: Gradient,
    released: bool,
}

impl Policy for GradientPolicy {
    fn name(&self) -> &'static str {
        "gradient"
    }
    fn start(&mut self, _c: &Ctx) {
        self.grad.reset();
        self.released = false;
    }
    fn decide(&mut self, c: &Ctx, phase: SyncPhase) -> Decision {
        let w = window(c);
        self.grad.push(c.now_s, c.dw_rad_s);
        if c.dw_rad_s <= w.dw1_hi_rad_s {
            self.released = true;
        }
        let enable = phase == SyncPhase::DogEnabled
            || (c.stages_ready && self.grad.time_to(c.dw_rad_s, w.centre()) <= c.t_fly_s);
        Decision {
            duty: if self.released { 0.0 } else { 1.0 },
            enable,
            phase: if self.released {
                SyncPhase::Exhausting
            } else {
                SyncPhase::Loading
            },
            t_sync_s: None,
        }
    }
}

/// Lead-time cut-off with learning \[32\]: brake at full, exhaust a lead time τ before the predicted
/// synchronous speed (window centre); start the dog by the gradient prediction; after each shift
/// correct τ by (measured contact mismatch − window centre) / measured maximal speed gradient.
#[derive(Debug, Clone)]
pub struct LeadTimePolicy {
    grad: Gradient,
    released: bool,
    /// Learned lead time per gear and sub-algorithm (s).
    tau_s: [[f64; 2]; 16],
    gear: usize,
    mode: usize,
}

impl Default for LeadTimePolicy {
    fn default() -> Self {
        Self {
            grad: Gradient::default(),
            released: false,
            tau_s: [[Self::TAU0_S; 2]; 16],
            gear: 0,
            mode: 0,
        }
    }
}

impl LeadTimePolicy {
    /// Initial lead time: the dog's actuation time.
    pub const TAU0_S: f64 = 0.1;
    /// Learned lead time for a gear and sub-algorithm.
    pub fn tau_s(&self, gear: u8, mode: SyncMode) -> f64 {
        self.tau_s[(gear as usize).min(15)][(mode == SyncMode::Moving) as usize]
    }
}

impl Policy for LeadTimePolicy {
    fn name(&self) -> &'static str {
        "leadtime"
    }
    fn start(&mut self, c: &Ctx) {
        self.grad.reset();
        self.released = false;
        self.gear = (c.gear.gear as usize).min(15);
        self.mode = (c.mode == SyncMode::Moving) as usize;
    }
    fn decide(&mut self, c: &Ctx, phase: SyncPhase) -> Decision {
        let w = window(c);
        self.grad.push(c.now_s, c.dw_rad_s);
        let t_pred = self.grad.time_to(c.dw_rad_s, w.centre());
        if t_pred <= self.tau_s[self.gear][self.mode] || c.dw_rad_s <= w.dw1_hi_rad_s {
            self.released = true;
        }
        let enable = phase == SyncPhase::DogEnabled || (c.stages_ready && t_pred <= c.t_fly_s);
        Decision {
            duty: if self.released { 0.0 } else { 1.0 },
            enable,
            phase: if self.released {
                SyncPhase::Exhausting
            } else {
                SyncPhase::Loading
            },
            t_sync_s: None,
        }
    }
    fn contact(&mut self, c: &Ctx, dw1: f64) {
        let w = window(c);
        if self.grad.max_abs > 1.0 {
            let tau = &mut self.tau_s[self.gear][self.mode];
            *tau = (*tau - (dw1 - w.centre()) / self.grad.max_abs).clamp(0.0, 0.5);
        }
    }
}

/// Algorithm names as used on the command line.
pub const ALGORITHMS: [&str; 4] = ["thesis", "window", "gradient", "leadtime"];

/// Build any of the four algorithms by name.
pub fn by_name(
    name: &str,
    params: &Params,
    lut: &Lut,
    rig: Rig,
) -> Result<Option<Box<dyn super::Controller>>, SyncError> {
    Ok(match name {
        "thesis" => Some(Box::new(Synchronizer::new(
            params,
            lut,
            rig,
            super::synchronizer::ThesisPolicy,
        )?)),
        "window" => Some(Box::new(Synchronizer::new(
            params,
            lut,
            rig,
            WindowPolicy::default(),
        )?)),
        "gradient" => Some(Box::new(Synchronizer::new(
            params,
            lut,
            rig,
            GradientPolicy::default(),
        )?)),
        "leadtime" => Some(Box::new(Synchronizer::new(
            params,
            lut,
            rig,
            LeadTimePolicy::default(),
        )?)),
        _ => None,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::time::Duration;

    /// `x` seconds as the controller's clock.
    fn secs(x: f64) -> Duration {
        Duration::from_secs_f64(x)
    }
    use crate::synchronizer::tests::synthetic_lut;
    use crate::{range_pos_of, split_pos_of, Controller, ShiftPhase, SyncInputs};

    fn inp(p: &Params, g: u8, dw: f64, w_os: f64, ph: ShiftPhase) -> SyncInputs {
        let gr = p.gear(g).unwrap();
        SyncInputs {
            w_is_rad_s: (dw + gr.i_ra * w_os) * gr.i_sp * gr.i_ma,
            w_os_rad_s: w_os,
            requested_gear: g,
            phase: ph,
            split_pos: split_pos_of(g),
            range_pos: range_pos_of(g),
            ..Default::default()
        }
    }

    #[test]
    fn gradient_prediction() {
        let mut g = Gradient::default();
        assert_eq!(g.time_to(10.0, 0.0), f64::INFINITY);
        for k in 0..6 {
            g.push(0.01 * k as f64, 50.0 - 100.0 * 0.01 * k as f64);
        }
        assert!((g.slope().unwrap() + 100.0).abs() < 1e-9);
        assert!((g.time_to(45.0, 5.0) - 0.4).abs() < 1e-9);
        assert_eq!(g.time_to(4.0, 5.0), 0.0);
        assert!((g.max_abs - 100.0).abs() < 1e-9);
    }

    #[test]
    fn window_brakes_at_full_until_the_enable_window() {
        let p = Params::thesis();
        let lut = synthetic_lut(&p);
        let mut s = by_name("window", &p, &lut, Rig::Vehicle).unwrap().unwrap();
        // not moving: enable window at Δω ≤ 30 (synthetic)
        let o = s.step(secs(0.0), &inp(&p, 1, 40.0, 0.0, ShiftPhase::InNeutral));
        assert_eq!((o.duty, o.dog_enable), (1.0, false));
        let o = s.step(
            secs(0.01),
            &inp(&p, 1, 29.0, 0.0, ShiftPhase::WaitingForDog),
        );
        assert_eq!((o.duty, o.dog_enable, o.actuations), (0.0, true, 1));
    }

    #[test]
    fn gradient_starts_the_dog_one_fly_time_ahead_and_keeps_braking_to_the_window() {
        let p = Params::thesis();
        let lut = synthetic_lut(&p);
        let mut s = by_name("gradient", &p, &lut, Rig::Vehicle)
            .unwrap()
            .unwrap();
        // moving (gear 5 at 30 rad/s output); synthetic window [−8, −5], centre −6.5; slope −100 rad/s²
        let mut t = 0.0;
        let mut dw = 30.0;
        let mut enabled_at = None;
        for _ in 0..100 {
            let o = s.step(secs(t), &inp(&p, 5, dw, 30.0, ShiftPhase::WaitingForDog));
            if o.dog_enable && enabled_at.is_none() {
                enabled_at = Some(dw);
                assert_eq!(o.duty, 1.0, "still braking when the dog starts");
            }
            if dw <= -5.0 {
                assert_eq!(o.duty, 0.0, "released in the window");
                break;
            }
            t += 0.01;
            dw -= 1.0;
        }
        let e = enabled_at.unwrap();
        assert!(
            (e - (-6.5 + 100.0 * 0.1)).abs() <= 1.0 + 1e-9,
            "enabled at Δω = {e}"
        );
    }

    #[test]
    fn leadtime_cuts_off_early_and_learns() {
        let p = Params::thesis();
        let lut = synthetic_lut(&p);
        let mut s = Synchronizer::new(&p, &lut, Rig::Vehicle, LeadTimePolicy::default()).unwrap();
        let mut t = 0.0;
        let mut dw = 30.0;
        let mut cut = None;
        for _ in 0..200 {
            let ph = if s.policy().released && dw < 0.0 {
                ShiftPhase::DogMoving
            } else {
                ShiftPhase::WaitingForDog
            };
            let o = s.step(secs(t), &inp(&p, 5, dw, 30.0, ph));
            if o.duty == 0.0 && cut.is_none() {
                cut = Some(dw);
            }
            t += 0.01;
            dw -= 1.0;
            if dw < -30.0 {
                break;
            }
        }
        // τ0 = 0.1 s at −100 rad/s²: cut-off 10 rad/s above the centre −6.5
        let c = cut.unwrap();
        assert!((c - 3.5).abs() <= 1.0 + 1e-9, "cut off at {c}");
        // contact well below the centre → τ must grow
        assert!(s.policy().tau_s(5, SyncMode::Moving) > LeadTimePolicy::TAU0_S);
    }
}
