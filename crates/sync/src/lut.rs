//! Versioned look-up tables of the synchronizer (thesis 3.2.2–3.2.4): one JSON file per gearbox
//! configuration, stamped with the hash of the physics parameters it was generated from.
//!
//! The controller refuses a table whose hash does not match its parameters.

use super::SyncError;
use dogsync_physics::params::{Params, Rig};
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};

/// Format version of the table file; bump on any incompatible change.
pub const LUT_FORMAT_VERSION: u32 = 1;

/// A polyline on the (Δω, p) plane, in plotting order.
#[derive(Debug, Clone, Default, Serialize, Deserialize, PartialEq)]
pub struct Polyline {
    /// Mismatch speeds Δω of the points (rad/s).
    pub dw_rad_s: Vec<f64>,
    /// Chamber pressures of the points [Pa, absolute].
    pub p_pa: Vec<f64>,
}

impl Polyline {
    /// An empty polyline.
    pub fn new() -> Self {
        Self::default()
    }
    /// Append the point (Δω (rad/s), p (Pa)).
    pub fn push(&mut self, dw: f64, p: f64) {
        self.dw_rad_s.push(dw);
        self.p_pa.push(p);
    }
    /// Number of points.
    pub fn len(&self) -> usize {
        self.dw_rad_s.len()
    }
    /// Whether there are no points.
    pub fn is_empty(&self) -> bool {
        self.dw_rad_s.is_empty()
    }
    /// The points as (Δω, p) pairs.
    pub fn points(&self) -> Vec<(f64, f64)> {
        self.dw_rad_s
            .iter()
            .copied()
            .zip(self.p_pa.iter().copied())
            .collect()
    }
    /// Smallest Δω on the line.
    pub fn dw_min(&self) -> f64 {
        self.dw_rad_s.iter().copied().fold(f64::INFINITY, f64::min)
    }
    /// Largest Δω on the line.
    pub fn dw_max(&self) -> f64 {
        self.dw_rad_s
            .iter()
            .copied()
            .fold(f64::NEG_INFINITY, f64::max)
    }
}

/// A decision curve crossed from the right (from higher Δω): the pressure border `p(Δω)`, Δω strictly
/// ascending, p non-decreasing. The state (Δω, p̂) has crossed it when `p̂ ≥ p(Δω)`; left of the
/// curve's first point every pressure counts as crossed, right of its last point none does.
#[derive(Debug, Clone, Default, Serialize, Deserialize, PartialEq)]
pub struct Curve {
    /// Mismatch speeds Δω, strictly ascending (rad/s).
    pub dw_rad_s: Vec<f64>,
    /// Border pressures p(Δω), non-decreasing [Pa, absolute].
    pub p_pa: Vec<f64>,
}

impl Curve {
    /// Build from points in any order: sorted by Δω, duplicates dropped, pressure made non-decreasing
    /// by a running maximum (conservative: never earlier than the raw border).
    pub fn from_points(pts: &[(f64, f64)]) -> Self {
        let mut v: Vec<(f64, f64)> = pts
            .iter()
            .copied()
            .filter(|(a, b)| a.is_finite() && b.is_finite())
            .collect();
        v.sort_by(|a, b| a.0.total_cmp(&b.0));
        let mut c = Curve::default();
        let mut pmax = f64::NEG_INFINITY;
        for (dw, p) in v {
            pmax = pmax.max(p);
            if c.dw_rad_s.last().is_some_and(|&l| dw - l < 1e-9) {
                *c.p_pa.last_mut().unwrap() = pmax;
                continue;
            }
            c.dw_rad_s.push(dw);
            c.p_pa.push(pmax);
        }
        c
    }

    /// Border pressure at Δω (linear interpolation); −∞ left of the curve, +∞ right of it.
    pub fn p_at(&self, dw: f64) -> f64 {
        let x = &self.dw_rad_s;
        let n = x.len();
        if n == 0 || dw > x[n - 1] {
            return f64::INFINITY;
        }
        if dw < x[0] {
            return f64::NEG_INFINITY;
        }
        let k = x.partition_point(|&v| v <= dw);
        if k >= n {
            return self.p_pa[n - 1];
        }
        let (x0, x1, y0, y1) = (x[k - 1], x[k], self.p_pa[k - 1], self.p_pa[k]);
        y0 + (y1 - y0) * (dw - x0) / (x1 - x0)
    }

    /// Has the state (Δω, p̂) crossed this curve from the right?
    pub fn crossed(&self, dw: f64, p: f64) -> bool {
        p >= self.p_at(dw)
    }

    /// The curve's points as a polyline (for plotting).
    pub fn polyline(&self) -> Polyline {
        Polyline {
            dw_rad_s: self.dw_rad_s.clone(),
            p_pa: self.p_pa.clone(),
        }
    }
}

/// A table y(x), x ascending, linear interpolation, clamped at the ends.
#[derive(Debug, Clone, Default, Serialize, Deserialize, PartialEq)]
pub struct Table {
    /// Abscissae, ascending.
    pub x: Vec<f64>,
    /// Values at the abscissae.
    pub y: Vec<f64>,
}

impl Table {
    /// y(x) by linear interpolation, clamped to the end values (NaN for an empty table).
    pub fn at(&self, x: f64) -> f64 {
        let n = self.x.len();
        if n == 0 {
            return f64::NAN;
        }
        if x <= self.x[0] {
            return self.y[0];
        }
        if x >= self.x[n - 1] {
            return self.y[n - 1];
        }
        let k = self.x.partition_point(|&v| v <= x);
        let (x0, x1, y0, y1) = (self.x[k - 1], self.x[k], self.y[k - 1], self.y[k]);
        y0 + (y1 - y0) * (x - x0) / (x1 - x0)
    }
}

/// Prior-art target window, calibrated outside the uncertain zone at supply pressure (thesis 3.1,
/// "synchronized state 1"): mismatch at face contact in `[dw1_lo, dw1_hi]`; the fixed-window
/// baseline enables the dog when Δω ≤ `dw0_enable` (the window centre carried back from a full chamber).
#[derive(Debug, Clone, Default, Serialize, Deserialize, PartialEq)]
pub struct PriorArtWindow {
    /// Lower end of the target mismatch at face contact (rad/s).
    pub dw1_lo_rad_s: f64,
    /// Upper end of the target mismatch at face contact (rad/s).
    pub dw1_hi_rad_s: f64,
    /// The fixed-window baseline enables the dog at or below this Δω (rad/s).
    pub dw0_enable_rad_s: f64,
}

impl PriorArtWindow {
    /// Centre of the target window (rad/s).
    pub fn centre(&self) -> f64 {
        0.5 * (self.dw1_lo_rad_s + self.dw1_hi_rad_s)
    }
}

/// Curves of the not-moving sub-algorithm (ω2 = 0, Figures 41, 43, 46–47).
#[derive(Debug, Clone, Default, Serialize, Deserialize, PartialEq)]
pub struct NotMoving {
    /// Uncertain zone border at t1: Δω1(p), P = 1 right of it.
    pub zone_t1: Polyline,
    /// The same border carried back to t0 (uncertain starting zone border).
    pub zone_t0: Polyline,
    /// Synchronized state (59) at t1 (closed polygon).
    pub sync_t1: Polyline,
    /// Optimal starting zone at t0 (closed polygon).
    pub start_zone: Polyline,
    /// Exhaust zone (closed polygon).
    pub exhaust_zone: Polyline,
    /// Right border of the exhaust zone: stop loading when crossed.
    pub exhaust_curve: Curve,
    /// Right border of the optimal starting zone: enable the dog when crossed.
    pub starting_curve: Curve,
    /// Width of the synchronized state (59) (rad/s).
    pub window_rad_s: f64,
    /// The prior-art target window when not moving.
    pub prior_art: PriorArtWindow,
}

/// Curves of the moving sub-algorithm for one vehicle-speed window (Figures 42, 44, 49–51).
#[derive(Debug, Clone, Default, Serialize, Deserialize, PartialEq)]
pub struct MovingWindow {
    /// Sliding-dog speed ω2 = i_ra ω_os at the window's lower edge (the curves are made there).
    pub w2_rad_s: f64,
    /// Input shaft speed after engagement at that ω2 (rpm).
    pub w_is_after_rpm: f64,
    /// Closed uncertain zone at t1 (empty when it has disappeared).
    pub zone_t1: Polyline,
    /// The t1 zone border carried back to t0.
    pub zone_t0: Polyline,
    /// Synchronized state (60) at t1 and the optimal starting zone at t0.
    pub sync_t1: Polyline,
    /// Optimal starting zone at t0 (closed polygon).
    pub start_zone: Polyline,
    /// Reverse transform of Δω1 = 0.
    pub zero_speed: Polyline,
    /// Load until crossed; then exhaust and enable the dog in the same cycle.
    pub limit_curve: Curve,
    /// Time to reach the limit curve when loading starts now at Δω from ambient pressure.
    pub t_sync_s: Table,
    /// Width of the synchronized state (60) (rad/s).
    pub window_rad_s: f64,
}

/// All curves of one gear on one rig.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
pub struct GearCurves {
    /// Gear number, 1..=12.
    pub gear: u8,
    /// The rig the curves were made for (sets J2).
    pub rig: Rig,
    /// Optimal mismatch speed (25) with this rig's output inertia.
    pub dw_opt_rad_s: f64,
    /// Lowest mismatch of the starting zone, not moving (74).
    pub dw_exh_min_rad_s: f64,
    /// Separating output shaft speed (80): moving if ω_os ≥ this.
    pub w_out_sel_rad_s: f64,
    /// Curves of the not-moving sub-algorithm.
    pub not_moving: NotMoving,
    /// Ascending by `w2_rad_s`; the first window starts at the separating speed.
    pub moving: Vec<MovingWindow>,
    /// The prior-art target window when moving.
    pub moving_prior_art: PriorArtWindow,
}

impl GearCurves {
    /// The moving window for the sliding-dog speed ω2: the highest window whose lower edge ≤ ω2.
    pub fn moving_window(&self, w2_rad_s: f64) -> Option<&MovingWindow> {
        let mut best = self.moving.first()?;
        for w in &self.moving {
            if w.w2_rad_s <= w2_rad_s + 1e-9 {
                best = w;
            }
        }
        Some(best)
    }
}

/// The look-up table file of one gearbox configuration.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
pub struct Lut {
    /// File format version ([`LUT_FORMAT_VERSION`]).
    pub format_version: u32,
    /// `Params::hash_hex()` of the parameters the curves were generated from.
    pub params_hash: String,
    /// Version and settings of the generator (`dogsync curves`), as text.
    pub generator: String,
    /// Dog free-fly time t1 − t0 the curves assume (s).
    pub t_fly_s: f64,
    /// Curves per gear and rig.
    pub curves: Vec<GearCurves>,
}

impl Lut {
    /// Curves of a gear on a rig.
    pub fn gear(&self, gear: u8, rig: Rig) -> Option<&GearCurves> {
        self.curves.iter().find(|c| c.gear == gear && c.rig == rig)
    }

    /// Refuse a table made for other parameters or an incompatible format.
    pub fn check(&self, params: &Params, origin: &str) -> Result<(), SyncError> {
        if self.format_version != LUT_FORMAT_VERSION {
            return Err(SyncError::LutVersion {
                path: origin.into(),
                found: self.format_version,
                expected: LUT_FORMAT_VERSION,
            });
        }
        let h = params.hash_hex();
        if self.params_hash != h {
            return Err(SyncError::LutHashMismatch {
                path: origin.into(),
                lut: self.params_hash.clone(),
                params: h,
            });
        }
        Ok(())
    }

    /// Gears present for a rig, to verify completeness.
    pub fn require_gears(&self, rig: Rig, gears: &[u8], origin: &str) -> Result<(), SyncError> {
        for &g in gears {
            if self.gear(g, rig).is_none() {
                return Err(SyncError::LutMissingGear {
                    path: origin.into(),
                    gear: g,
                    rig,
                });
            }
        }
        Ok(())
    }

    /// Read a table and check it against the parameters.
    pub fn load(path: &Path, params: &Params) -> Result<Self, SyncError> {
        let name = path.display().to_string();
        let text = std::fs::read_to_string(path).map_err(|e| SyncError::Io {
            path: name.clone(),
            source: e,
        })?;
        let lut: Lut = serde_json::from_str(&text).map_err(|e| SyncError::LutParse {
            path: name.clone(),
            source: e,
        })?;
        lut.check(params, &name)?;
        Ok(lut)
    }

    /// Write the table as pretty JSON (creating the directory).
    pub fn save(&self, path: &Path) -> Result<(), SyncError> {
        let name = path.display().to_string();
        if let Some(d) = path.parent() {
            std::fs::create_dir_all(d).map_err(|e| SyncError::Io {
                path: d.display().to_string(),
                source: e,
            })?;
        }
        let text = serde_json::to_string(self).expect("lut serializes");
        std::fs::write(path, text).map_err(|e| SyncError::Io {
            path: name,
            source: e,
        })
    }
}

/// Default file name of the table for a parameter set: `<dir>/gearbox-<hash>.json`.
pub fn default_path(dir: &Path, params: &Params) -> PathBuf {
    dir.join(format!("gearbox-{}.json", params.hash_hex()))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn curve_is_sorted_monotone_and_crossed_from_the_right() {
        let c = Curve::from_points(&[(3.0, 4e5), (1.0, 2e5), (2.0, 1.5e5), (4.0, 6e5)]);
        assert_eq!(c.dw_rad_s, vec![1.0, 2.0, 3.0, 4.0]);
        assert_eq!(c.p_pa, vec![2e5, 2e5, 4e5, 6e5], "running maximum");
        assert_eq!(c.p_at(2.5), 3e5);
        assert!(c.crossed(0.5, 1.0), "left of the curve: any pressure");
        assert!(!c.crossed(5.0, 1e9), "right of the curve: never");
        assert!(c.crossed(3.5, 5.1e5) && !c.crossed(3.5, 4.9e5));
    }

    #[test]
    fn table_clamps_and_interpolates() {
        let t = Table {
            x: vec![0.0, 10.0],
            y: vec![1.0, 2.0],
        };
        assert_eq!(t.at(-5.0), 1.0);
        assert_eq!(t.at(5.0), 1.5);
        assert_eq!(t.at(50.0), 2.0);
    }

    #[test]
    fn refuses_a_hash_mismatch_with_a_clear_error() {
        let p = Params::thesis();
        let mut lut = Lut {
            format_version: LUT_FORMAT_VERSION,
            params_hash: p.hash_hex(),
            generator: "test".into(),
            t_fly_s: 0.1,
            curves: vec![],
        };
        assert!(lut.check(&p, "x.json").is_ok());
        lut.params_hash = "0123456789abcdef".into();
        let e = lut.check(&p, "x.json").unwrap_err().to_string();
        assert!(
            e.contains("x.json") && e.contains("0123456789abcdef") && e.contains(&p.hash_hex()),
            "{e}"
        );
        lut.params_hash = p.hash_hex();
        lut.format_version = 99;
        assert!(lut
            .check(&p, "x.json")
            .unwrap_err()
            .to_string()
            .contains("99"));
        let dir = std::env::temp_dir().join(format!("dogsync-lut-{}", std::process::id()));
        let path = dir.join("bad.json");
        std::fs::create_dir_all(&dir).unwrap();
        std::fs::write(&path, "{not json").unwrap();
        let e = Lut::load(&path, &p).unwrap_err().to_string();
        assert!(e.contains("bad.json"), "{e}");
        std::fs::remove_dir_all(&dir).ok();
    }
}
