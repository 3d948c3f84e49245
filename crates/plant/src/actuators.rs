//! Position actuators of the gearbox (clutch, main shift, split, range): a constant-speed stroke
//! between positions, with the full stroke taking the configured time.

/// A linear actuator: position moves towards `target` at 2/`t_full_s` per second on the −1 … 1 scale
/// (a full stroke from −1 to +1, or 0 to 1 for the clutch with `span = 1`, takes `t_full_s`).
#[derive(Debug, Clone, PartialEq)]
pub struct Actuator {
    pub pos: f64,
    pub target: f64,
    /// Time for the stroke `span` (s).
    pub t_full_s: f64,
    pub span: f64,
}

impl Actuator {
    pub fn new(pos: f64, t_full_s: f64, span: f64) -> Self {
        Self {
            pos,
            target: pos,
            t_full_s,
            span,
        }
    }
    /// Command a new position.
    pub fn go(&mut self, target: f64) {
        self.target = target;
    }
    /// Advance by dt; returns true once at the target.
    pub fn step(&mut self, dt: f64) -> bool {
        let v = self.span / self.t_full_s.max(1e-9);
        let d = self.target - self.pos;
        let m = v * dt.max(0.0);
        if d.abs() <= m {
            self.pos = self.target;
        } else {
            self.pos += m * d.signum();
        }
        self.done()
    }
    pub fn done(&self) -> bool {
        (self.pos - self.target).abs() < 1e-12
    }
    pub fn moving(&self) -> bool {
        !self.done()
    }
    /// Time left to reach the target (s).
    pub fn remaining_s(&self) -> f64 {
        (self.target - self.pos).abs() * self.t_full_s / self.span
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn full_stroke_takes_the_configured_time() {
        let mut a = Actuator::new(-1.0, 0.4, 2.0);
        a.go(1.0);
        let mut t: f64 = 0.0;
        while !a.step(0.01) {
            t += 0.01;
            assert!(t < 1.0);
        }
        assert!((t + 0.01 - 0.4).abs() < 1e-9, "{t}");
        let mut c = Actuator::new(0.0, 0.15, 1.0);
        c.go(1.0);
        assert!((c.remaining_s() - 0.15).abs() < 1e-12);
        c.step(0.05);
        assert!((c.pos - 1.0 / 3.0).abs() < 1e-12 && c.moving());
    }
}
