//! Engagement probability map (thesis Section 2.4): P of the numerical model over a (Δω, p) grid at a
//! given gear, rig, ω_is,4 and start time, chamber exhausting (u = 0) as in the thesis' map script.
//! Parallel over the pressure rows (rayon).

use crate::numerical::{self, Case, Duty, Options, Start};
use crate::params::{Gear, Params, Rig};
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

/// Errors of map specification.
#[derive(Debug, thiserror::Error, PartialEq)]
pub enum MapError {
    /// A grid specification is malformed (`name` is the grid, `why` the problem).
    #[error("grid {name}: {why} (expected LO:HI:N with N >= 1 points)")]
    BadGrid {
        /// Which grid (`dw` or `p`).
        name: String,
        /// What is wrong with it.
        why: String,
    },
    /// The Δω grid starts below −ω2 [rad/s]: the input shaft would turn backwards (eq 48).
    #[error("grid dw starts at {lo} rad/s, below -w2 = {min} rad/s: the input shaft cannot turn backwards (eq 48)")]
    BackwardsInput {
        /// First Δω of the grid (rad/s).
        lo: f64,
        /// −ω2 (rad/s).
        min: f64,
    },
    /// A pressure grid end lies outside [lo, hi] Pa (half ambient to twice supply).
    #[error("grid p: pressures must lie within [{lo}, {hi}] Pa, found {found} Pa")]
    BadPressure {
        /// Lower bound (Pa).
        lo: f64,
        /// Upper bound (Pa).
        hi: f64,
        /// The offending grid end (Pa).
        found: f64,
    },
    /// A quantity is not finite or outside its physical range.
    #[error("{what} = {value:?} is outside the physical range {range}")]
    OutOfRange {
        /// Name of the quantity.
        what: &'static str,
        /// The rejected value.
        value: f64,
        /// The accepted range, as text.
        range: String,
    },
}

/// Largest mismatch speed |Δω| taken (rad/s) (≈ 9 550 rpm between the dog rings; a truck input
/// shaft turns below 3 000 rpm).
pub const DW_LIMIT_RAD_S: f64 = 1000.0;
/// Largest input shaft speed after the shift ω_is,4 taken (rpm).
pub const W_IS4_LIMIT_RPM: f64 = 10_000.0;

/// Check a mismatch speed and an input shaft speed against the physical ranges.
pub fn check_ranges(dw_rad_s: &[f64], w_is4_rpm: f64) -> Result<(), MapError> {
    for &dw in dw_rad_s {
        if dw.is_nan() || dw.abs() > DW_LIMIT_RAD_S {
            return Err(MapError::OutOfRange {
                what: "mismatch speed dw [rad/s]",
                value: dw,
                range: format!("-{DW_LIMIT_RAD_S}..{DW_LIMIT_RAD_S} rad/s (about ±9550 rpm)"),
            });
        }
    }
    if !(0.0..=W_IS4_LIMIT_RPM).contains(&w_is4_rpm) {
        return Err(MapError::OutOfRange {
            what: "input shaft speed w_is4 [rpm]",
            value: w_is4_rpm,
            range: format!("0..{W_IS4_LIMIT_RPM} rpm"),
        });
    }
    Ok(())
}

/// Inclusive linear grid of `n` points from `lo` to `hi`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Grid {
    /// First point.
    pub lo: f64,
    /// Last point (equal to `lo` when `n` = 1).
    pub hi: f64,
    /// Number of points, ≥ 1.
    pub n: usize,
}

impl Grid {
    /// Parse `LO:HI:N`.
    pub fn parse(s: &str, name: &str) -> Result<Grid, MapError> {
        let bad = |why: String| MapError::BadGrid {
            name: name.to_string(),
            why,
        };
        let f: Vec<&str> = s.split(':').collect();
        if f.len() != 3 {
            return Err(bad(format!("{s:?} has {} fields", f.len())));
        }
        let num = |x: &str| {
            x.trim()
                .parse::<f64>()
                .ok()
                .filter(|v| v.is_finite())
                .ok_or_else(|| bad(format!("{x:?} is not a number")))
        };
        let (lo, hi) = (num(f[0])?, num(f[1])?);
        let n: usize = f[2]
            .trim()
            .parse()
            .map_err(|_| bad(format!("{:?} is not a point count", f[2])))?;
        if n == 0 || n > 100_000 {
            return Err(bad(format!("N = {n} must be in 1..=100000")));
        }
        if hi < lo {
            return Err(bad(format!("HI = {hi} is below LO = {lo}")));
        }
        Ok(Grid { lo, hi, n })
    }

    /// The k-th point.
    pub fn at(&self, k: usize) -> f64 {
        if self.n == 1 {
            self.lo
        } else {
            self.lo + (self.hi - self.lo) * k as f64 / (self.n - 1) as f64
        }
    }

    /// All `n` points, `lo` first.
    pub fn points(&self) -> Vec<f64> {
        (0..self.n).map(|k| self.at(k)).collect()
    }
}

/// What to map.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct MapSpec {
    /// The gear whose engagement is mapped.
    pub gear: Gear,
    /// Output side: bench or vehicle (sets J2).
    pub rig: Rig,
    /// Input shaft speed after the shift, ω_is,4 (rpm) (sets ω2 = ω_is,4/(i_sp i_ma), eq 46).
    pub w_is4_rpm: f64,
    /// Where each simulation starts: t0 (dog starts moving) or t1 (face contact).
    pub start: Start,
    /// Grid of the initial mismatch speed Δω (rad/s) (eq 47).
    pub dw: Grid,
    /// Grid of the initial chamber pressure p [Pa, absolute].
    pub p: Grid,
    /// Model switches of every simulation.
    pub options: Options,
}

impl MapSpec {
    /// Sliding dog speed ω2 (eq 46).
    pub fn w2_rad_s(&self) -> f64 {
        crate::params::rpm_to_rad_s(self.w_is4_rpm) / (self.gear.i_sp * self.gear.i_ma)
    }

    /// Check the grid against the domain (eq 48; ambient..supply with margins).
    pub fn validate(&self, params: &Params) -> Result<(), MapError> {
        check_ranges(&[self.dw.lo, self.dw.hi], self.w_is4_rpm)?;
        let w2 = self.w2_rad_s();
        if self.dw.lo < -w2 - 1e-9 {
            return Err(MapError::BackwardsInput {
                lo: self.dw.lo,
                min: -w2,
            });
        }
        let (lo, hi) = (
            0.5 * params.pneumatics.p_amb_pa,
            2.0 * params.pneumatics.p_sup_pa,
        );
        for v in [self.p.lo, self.p.hi] {
            if !(lo..=hi).contains(&v) {
                return Err(MapError::BadPressure { lo, hi, found: v });
            }
        }
        Ok(())
    }
}

/// A computed map: `prob[ip * dw.len() + idw]`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Map {
    /// The Δω grid points (rad/s).
    pub dw_rad_s: Vec<f64>,
    /// The pressure grid points [Pa, absolute].
    pub p_pa: Vec<f64>,
    /// Engagement probability per cell, `prob[ip * dw_rad_s.len() + idw]` (eq 24, 45).
    pub prob: Vec<f64>,
}

impl Map {
    /// Engagement probability at Δω index `idw` and pressure index `ip`.
    pub fn at(&self, idw: usize, ip: usize) -> f64 {
        self.prob[ip * self.dw_rad_s.len() + idw]
    }

    /// Fraction of grid points in the uncertain zone (P < 1).
    pub fn uncertain_fraction(&self) -> f64 {
        self.prob.iter().filter(|&&v| v < 1.0).count() as f64 / self.prob.len() as f64
    }

    /// Right border of the uncertain zone in a pressure row: the largest Δω with P < 1 (None if none).
    pub fn right_border(&self, ip: usize) -> Option<f64> {
        (0..self.dw_rad_s.len())
            .rev()
            .find(|&i| self.at(i, ip) < 1.0)
            .map(|i| self.dw_rad_s[i])
    }

    /// CSV text: `dw_rad_s,p_pa,P`.
    pub fn to_csv(&self) -> String {
        let mut s = String::with_capacity(self.prob.len() * 32);
        s.push_str("dw_rad_s,p_pa,P\n");
        for (ip, p) in self.p_pa.iter().enumerate() {
            for (idw, w) in self.dw_rad_s.iter().enumerate() {
                s.push_str(&format!("{w},{p},{}\n", self.at(idw, ip)));
            }
        }
        s
    }
}

/// Compute the map; `progress(rows_done)` is called after each pressure row (from worker threads).
pub fn compute(params: &Params, spec: &MapSpec, progress: &(dyn Fn(u64) + Sync)) -> Map {
    let dw = spec.dw.points();
    let ps = spec.p.points();
    let w2 = spec.w2_rad_s();
    let rows: Vec<Vec<f64>> = ps
        .par_iter()
        .map(|&p0| {
            let row = dw
                .iter()
                .map(|&d| {
                    let c = Case {
                        gear: spec.gear,
                        rig: spec.rig,
                        w2_rad_s: w2,
                        start: spec.start,
                        dw0_rad_s: d.max(-w2),
                        p0_pa: p0,
                        duty: Duty::Const(0.0),
                    };
                    numerical::engage(params, &c, &spec.options).p_engage
                })
                .collect();
            progress(1);
            row
        })
        .collect();
    Map {
        dw_rad_s: dw,
        p_pa: ps,
        prob: rows.into_iter().flatten().collect(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn spec(p: &Params, gear: u8, rpm: f64, dw: Grid, pg: Grid) -> MapSpec {
        MapSpec {
            gear: p.gear(gear).unwrap(),
            rig: Rig::Vehicle,
            w_is4_rpm: rpm,
            start: Start::T1,
            dw,
            p: pg,
            options: Options::default(),
        }
    }

    #[test]
    fn grid_parsing() {
        let g = Grid::parse("0:12:400", "dw").unwrap();
        assert_eq!((g.at(0), g.at(399), g.n), (0.0, 12.0, 400));
        assert!(Grid::parse("0:12", "dw").is_err());
        assert!(Grid::parse("5:1:10", "dw").is_err());
        assert!(Grid::parse("0:1:0", "dw")
            .unwrap_err()
            .to_string()
            .contains("dw"));
    }

    #[test]
    fn not_moving_right_border_moves_to_higher_dw_with_pressure() {
        let p = Params::thesis();
        for gear in [1u8, 3, 5] {
            let s = spec(
                &p,
                gear,
                0.0,
                Grid {
                    lo: 0.0,
                    hi: 12.0,
                    n: 241,
                },
                Grid {
                    lo: 1.04e5,
                    hi: 5e5,
                    n: 5,
                },
            );
            let m = compute(&p, &s, &|_| {});
            let borders: Vec<f64> = (0..5).map(|i| m.right_border(i).unwrap()).collect();
            for w in borders.windows(2) {
                assert!(w[1] > w[0], "gear {gear}: {borders:?}");
            }
            // the zone reaches Δω = 0 and the minimum is P_min
            let pmin = crate::analytical::p_min(&p);
            assert!((m.at(0, 0) - pmin).abs() < 1e-3);
            if gear == 5 {
                // lower gear wheel inertia stretches the zone
                let s1 = spec(&p, 1, 0.0, s.dw, s.p);
                let m1 = compute(&p, &s1, &|_| {});
                assert!(m1.right_border(4).unwrap() < borders[4]);
            }
        }
    }

    #[test]
    fn slowly_moving_zone_changes_strongly_between_3_6_9_50_rpm() {
        let p = Params::thesis();
        let g = p.gear(5).unwrap();
        let mut maps = Vec::new();
        for rpm in [3.0, 6.0, 9.0, 50.0] {
            let w2 = crate::params::rpm_to_rad_s(rpm) / (g.i_sp * g.i_ma);
            let lo = (-w2).max(-4.0);
            let s = spec(
                &p,
                5,
                rpm,
                Grid {
                    lo,
                    hi: 10.0,
                    n: 120,
                },
                Grid {
                    lo: 1.04e5,
                    hi: 5e5,
                    n: 30,
                },
            );
            maps.push(compute(&p, &s, &|_| {}));
        }
        // on the common part of the domain (Δω >= 0) compare consecutive maps
        let common = |m: &Map| -> Vec<f64> {
            let mut v = Vec::new();
            for ip in 0..m.p_pa.len() {
                for k in 0..=40 {
                    let w = 0.25 * k as f64;
                    let i = m.dw_rad_s.iter().position(|&x| x >= w - 1e-9).unwrap();
                    v.push(m.at(i, ip));
                }
            }
            v
        };
        let c: Vec<Vec<f64>> = maps.iter().map(common).collect();
        for k in 0..3 {
            let max_diff = c[k]
                .iter()
                .zip(&c[k + 1])
                .map(|(a, b)| (a - b).abs())
                .fold(0.0, f64::max);
            let frac = |v: &[f64]| v.iter().filter(|&&x| x < 1.0).count() as f64 / v.len() as f64;
            eprintln!(
                "step {k}: max |dP| {max_diff:.3}, zone {:.3} -> {:.3}",
                frac(&c[k]),
                frac(&c[k + 1])
            );
            assert!(max_diff > 0.2, "step {k}: {max_diff}");
            assert!(frac(&c[k + 1]) <= frac(&c[k]), "step {k}");
        }
        // at 50 rpm the left domain boundary is out of the uncertain zone at every pressure
        let m50 = &maps[3];
        for ip in 0..m50.p_pa.len() {
            assert_eq!(m50.at(0, ip), 1.0, "50 rpm, p {}", m50.p_pa[ip]);
        }
        // at 3 rpm high pressure at the lowest mismatch is uncertain
        assert!(maps[0].at(0, 29) < 1.0);
    }

    #[test]
    fn moving_gear_5_zone_shrinks_from_600_to_900_rpm() {
        let p = Params::thesis();
        let mut f = Vec::new();
        for rpm in [600.0, 700.0, 800.0, 900.0] {
            let s = spec(
                &p,
                5,
                rpm,
                Grid {
                    lo: -2.0,
                    hi: 8.0,
                    n: 120,
                },
                Grid {
                    lo: 1.04e5,
                    hi: 2.5e5,
                    n: 30,
                },
            );
            f.push(compute(&p, &s, &|_| {}).uncertain_fraction());
        }
        for w in f.windows(2) {
            assert!(w[1] < w[0], "{f:?}");
        }
        assert!(f[0] > 0.05 && f[3] < 0.5 * f[0], "{f:?}");
    }

    #[test]
    fn physical_ranges_are_checked() {
        assert!(check_ranges(&[0.0, 12.0], 0.0).is_ok());
        assert!(check_ranges(&[-DW_LIMIT_RAD_S, DW_LIMIT_RAD_S], W_IS4_LIMIT_RPM).is_ok());
        let e = check_ranges(&[1e300], 0.0).unwrap_err().to_string();
        assert!(
            e.contains("1e300") && e.contains("-1000..1000 rad/s"),
            "{e}"
        );
        assert!(check_ranges(&[f64::NAN], 0.0).is_err());
        assert!(check_ranges(&[0.0], 1e6)
            .unwrap_err()
            .to_string()
            .contains("0..10000 rpm"));
        assert!(check_ranges(&[0.0], -1.0).is_err());
    }
}
