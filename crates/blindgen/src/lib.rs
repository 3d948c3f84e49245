//! Recording generator of the blind diagnosis benchmark (`dogsync bench --diagnose-blind N --seed S`).
//!
//! **Independent by design.** This crate is a second implementation of the gearbox physics, written
//! from the thesis equations (shared/spec/model.md), config/gearbox.toml's nominal values and the wire
//! contract (shared/spec/can-interface.md). It depends on no other crate of the workspace — not on the
//! physics, the plant, the CAN codec or the diagnosis — so that the diagnosis is judged on recordings
//! whose errors are not its own. Where the project's plant makes a choice, this one makes a different
//! one:
//! - integrator: implicit midpoint rule with Newton iterations, 0.1 ms steps while the chamber or the
//!   dog faces are active and 1 ms otherwise, every valve switch and sample instant met exactly;
//! - chamber: always an energy balance (gas temperature as a state, wall heat exchange with a time
//!   constant; a nuisance 20 µs unless `thermal_chamber` is the drawn effect), never isothermal;
//!   orifice flow laminar within 0.1 % of equal pressures;
//! - clutch: a drive that travels from engaged to open in 0.10–0.18 s, its torque capacity vanishing at
//!   a kiss point of 70–90 %; the input shaft slips against the engine until then;
//! - the I/O unit samples at +1 ms ± up to 0.5 ms and stamps its frames on its own schedule (± up to
//!   80 µs), quantises to 0.125 rpm / 50 Pa / 0.4 %, and 0–1 % of all frames are lost on the bus
//!   (a lost command does not reach the valve);
//! - vehicle sessions are run by this crate's own sequencer and synchronizer (a lead-time rule on the
//!   measured mismatch slope), not by the project's controller;
//! - its own frame encoder and candump writer (`wire`), its own random source (`rng`).
//!
//! A case ([`case::generate`]) draws the recording's conditions, the five nominal parameters within
//! ±15 % of the configured ones, and none / one library effect / a pair / one effect outside the
//! library; each effect's magnitude is log-uniform between the smallest this recording reveals
//! ([`case::REVEAL_CHI2`]: signature energy after the nominal parameters absorbed what they can,
//! weighted by noise, quantisation and timing scatter) and 4× that.
//!
//! Read first: [`case::generate`] → [`case::Case`] (its `recorded` frames are what the diagnosis sees,
//! everything else is the truth it is scored against).
//!
//! - [`case`]: drawing a case (conditions, true parameters, class, effects) and sizing the effects.
//! - [`session`]: the recording forms (bench session, vehicle synchronizations), the I/O unit's
//!   sampling, noise, quantisation and frame loss, and the generator's own sequencer.
//! - [`plant`]: the second implementation of the input side and the chamber ([`plant::Plant`]) with
//!   the hidden physics ([`plant::Hidden`]).
//! - [`wire`]: its own frame encoder and candump writer ([`wire::candump`]).
//! - [`rng`]: its own random source ([`rng::Rand`], xoshiro256**).
#![deny(missing_docs)]
pub mod case;
pub mod plant;
pub mod rng;
pub mod session;
pub mod wire;

#[cfg(test)]
mod tests {
    use crate::case::{generate, Class};
    use crate::session::Kind;

    #[test]
    fn a_case_is_reproducible_from_its_seed_and_seeds_differ() {
        let a = generate(100_000, 3, 6.0);
        let b = generate(100_000, 3, 6.0);
        assert_eq!(a.recorded.frames, b.recorded.frames);
        assert_eq!(a.effects, b.effects);
        let c = generate(100_001, 3, 6.0);
        assert_ne!(a.recorded.frames, c.recorded.frames);
    }

    #[test]
    fn draws_cover_the_classes_and_kinds() {
        let mut classes = std::collections::HashSet::new();
        let mut kinds = std::collections::HashSet::new();
        let mut sensors = std::collections::HashSet::new();
        for i in 0..30 {
            let c = generate(7, i, 3.0);
            classes.insert(c.class);
            kinds.insert(c.setup.kind);
            sensors.insert(c.setup.pressure_sensor);
            for e in &c.effects {
                assert!(
                    e.magnitude >= e.smallest && e.magnitude <= 4.0 * e.smallest,
                    "{e:?}"
                );
            }
            let t = c.truth.to_array();
            let n = crate::plant::Nominal::CONFIG.to_array();
            for j in 0..5 {
                assert!((t[j] / n[j] - 1.0).abs() <= 0.15 + 1e-12);
            }
        }
        assert!(classes.contains(&Class::Null) && classes.contains(&Class::Single));
        assert!(kinds.contains(&Kind::Bench) && kinds.contains(&Kind::Vehicle));
        assert_eq!(sensors.len(), 2);
    }
}
