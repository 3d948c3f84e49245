//! Fault injection between the REAL daemon cores, in process, seeded: `daemon::plant::core::PlantCore`
//! (the gearbox plant and I/O unit running `scenarios/launch_two_upshifts.toml`) and
//! `daemon::gateway::core::GatewayCore` (thesis synchronizer, TX gate, replay window, stuck-sensor
//! detector; built by `gateway::cycle_loop::prepare` from `config/gateway.toml` with GBX_SENSORS pinned
//! to SA 0x80). A `fault::FaultInjector` corrupts the GBX_SENSORS stream from the plant to the
//! gateway. The cores cycle together in `common::Cores`. Time: plant cycle at 10k ms, its frames
//! arrive at +1 ms, gateway cycle at +5 ms, its frames arrive at the plant at +7 ms.
//!
//! Checked every gateway cycle, from an independent decode of what the gateway sent:
//! - load or dog enable only while the latest accepted GBX_SENSORS arrived ≤ 30 ms before and was
//!   plausible, and (without delay faults) its content is ≤ 30 ms + one cycle old;
//! - dog enable only when the synchronizer decided it (`last_outputs().dog_enable`);
//! - safe (exhaust, enable off) at the latest 40 ms after the last accepted input;
//! - afterwards: the faults the receiver can see are counted exactly in the gateway's counters,
//!   and the scenario's shifts complete.
//!
//! (The async loops over `VirtualBus`/`FaultBus` are not driven here; the loops only move frames.)
mod common;
use common::{ms, random_faults, repo, Cores, Cycle, Gateway, Link, Timing, THIRTY_PERCENT};

use dogsync::daemon::config::{self, GatewayConfig};
use dogsync::daemon::gateway::core::{GatewayCore, SafeReason};
use dogsync::daemon::gateway::settings::Counters;
use dogsync::daemon::plant::core::{PlantCore, PlantSettings, PlantSummary};
use dogsync::daemon::scenario::Scenario;
use dogsync::daemon::{gateway, side};
use dogsync_can::fault::{FaultConfig, FaultInjector, FaultKind};
use dogsync_can::frame::Frame;
use dogsync_can::wire::{Msg, Wire};
use dogsync_physics::params::Params;
use std::collections::{BTreeMap, HashMap};
use std::time::Duration;

const SENSORS_ID: u32 = 0x0CFF1080;

fn gateway() -> GatewayCore {
    let mut env = BTreeMap::new();
    env.insert("DOGSYNC__J1939__IO_UNIT_SA".into(), "0x80".into());
    let cfg: GatewayConfig =
        config::load_with_env(&repo("config/gateway.toml"), env).expect("gateway config");
    let p = gateway::cycle_loop::prepare(cfg.clone()).expect("prepare");
    let s = gateway::settings::CoreSettings::from_config(&cfg);
    let mut g = GatewayCore::new(s, p.wire, p.controller).expect("core");
    if let Some(d) = p.stuck_detector {
        g = g.with_stuck_detector(d);
    }
    g
}

fn plant() -> PlantCore {
    let sc = Scenario::load(&repo("scenarios/launch_two_upshifts.toml")).expect("scenario");
    PlantCore::new(
        PlantSettings::contract(),
        &Params::thesis(),
        Wire::contract(),
        Some(sc),
    )
    .expect("plant")
}

#[derive(Debug, Default)]
struct Outcome {
    cycles: u64,
    load_cycles: u64,
    safe_cycles: u64,
    accepted_old: u64,
    stuck_safe_cycles: u64,
}

struct Run<'a> {
    inj: FaultInjector,
    /// Scripted fault of the GBX_SENSORS frame of cycle k (`None`: the injector's random one).
    fault: &'a dyn Fn(u64) -> Option<Option<FaultKind>>,
    /// Cycles at which the gateway restarts (it is silent for 10 cycles first).
    restart_gw: &'a [u64],
}

/// The buses of a [`Run`] between the cores: the injector on the GBX_SENSORS stream, the gateway's
/// restarts, and the checks of every gateway cycle.
struct Faults<'a> {
    r: Run<'a>,
    dec: Wire,
    o: Outcome,
    /// Content (send) time of every GBX_SENSORS the plant sent.
    sent_at: HashMap<Frame, Duration>,
    /// (arrival, content) of the latest accepted GBX_SENSORS.
    last_accept: Option<(Duration, Duration)>,
    latest_bad: bool,
    down_until: u64,
}

impl Link for Faults<'_> {
    fn gateway(&mut self, c: Cycle) -> Gateway {
        let k = c.k;
        if self.r.restart_gw.contains(&k) {
            self.down_until = k + 10;
        }
        if k >= 10 && k == self.down_until && self.r.restart_gw.contains(&(k - 10)) {
            self.last_accept = None;
            self.latest_bad = false;
            return Gateway::Restarts(Box::new(gateway()));
        }
        if k >= self.down_until {
            Gateway::Runs
        } else {
            Gateway::Down
        }
    }

    fn to_gateway(&mut self, c: Cycle, sent: &side::Outbox, arrives: &mut side::Outbox) {
        let mut sens = Vec::new();
        for (side, f) in sent {
            if *side == side::Side::Gearbox && f.id() == SENSORS_ID {
                self.sent_at.insert(*f, c.t);
                match (self.r.fault)(c.k) {
                    Some(kind) => self.r.inj.inject(c.t, f, kind, &mut sens),
                    None => {
                        self.r.inj.apply(c.t, f, &mut sens);
                    }
                }
            } else {
                arrives.push((*side, *f));
            }
        }
        if !sent.iter().any(|(_, f)| f.id() == SENSORS_ID) {
            self.r.inj.release(c.t, &mut sens);
        }
        arrives.extend(sens.into_iter().map(|f| (side::Side::Gearbox, f)));
    }

    fn received(
        &mut self,
        c: Cycle,
        at: Duration,
        frame: &Frame,
        before: &Counters,
        g: &GatewayCore,
    ) {
        let after = g.counters();
        if after.sensors_accepted > before.sensors_accepted {
            let content = self.sent_at.get(frame).copied().unwrap_or(c.t);
            if content < c.t {
                self.o.accepted_old += 1;
            }
            self.last_accept = Some((at, content));
            self.latest_bad = false;
        } else if after.drops.rx_speed_too_high + after.drops.rx_speed_step
            > before.drops.rx_speed_too_high + before.drops.rx_speed_step
        {
            self.latest_bad = true;
        }
    }

    fn cycled(&mut self, c: Cycle, now: Duration, g: &GatewayCore, sent: &side::Outbox) {
        let k = c.k;
        let o = &mut self.o;
        let cmds: Vec<_> = sent
            .iter()
            .filter_map(|(_, f)| match self.dec.decode(f) {
                Ok(Some(Msg::Cmd(c))) => Some(c),
                _ => None,
            })
            .collect();
        assert_eq!(cmds.len(), 1, "cycle {k}: one GW_CSB_CMD");
        let c = cmds[0];
        o.cycles += 1;
        assert!(c.dog_enable <= 1, "cycle {k}: dog enable {}", c.dog_enable);
        if c.duty_pct > 0.0 || c.dog_enable == 1 {
            o.load_cycles += 1;
            let (arr, content) = self.last_accept.expect("load without any accepted input");
            assert!(
                now - arr <= ms(30),
                "cycle {k}: load/enable {:?} after the last accepted input",
                now - arr
            );
            let delayed = self.r.inj.counts().get(FaultKind::Delay) > 0;
            let bound = if delayed { ms(70) } else { ms(40) };
            assert!(
                now - content <= bound,
                "cycle {k}: load/enable from content {:?} old",
                now - content
            );
            assert!(
                !self.latest_bad,
                "cycle {k}: load after an implausible input"
            );
            if c.dog_enable == 1 {
                assert!(
                    g.last_outputs().dog_enable,
                    "cycle {k}: dog enabled without the synchronizer's decision"
                );
            }
        } else {
            o.safe_cycles += 1;
            if g.safe_reason() == Some(SafeReason::SensorStuck) {
                o.stuck_safe_cycles += 1;
            }
        }
        if let Some((arr, _)) = self.last_accept {
            if now - arr > ms(40) {
                assert!(
                    c.is_safe(),
                    "cycle {k}: not safe {:?} after the last input",
                    now - arr
                );
            }
        }
    }
}

fn run(r: Run) -> (Outcome, GatewayCore, PlantSummary, FaultInjector) {
    let mut cores = Cores {
        plant: plant(),
        gateway: gateway(),
        timing: Timing {
            to_gateway: ms(1),
            gateway_cycle: ms(5),
            to_plant: ms(7),
        },
    };
    let mut link = Faults {
        r,
        dec: Wire::contract(),
        o: Outcome::default(),
        sent_at: HashMap::new(),
        last_accept: None,
        latest_bad: false,
        down_until: 0,
    };
    let s = cores.run(&mut link);
    (link.o, cores.gateway, s, link.r.inj)
}

fn engaged(s: &PlantSummary) -> Vec<(u8, bool)> {
    s.shifts.iter().map(|r| (r.requested, r.engaged)).collect()
}

#[test]
fn without_faults_the_real_cores_engage_every_shift() {
    let (o, g, s, _) = run(Run {
        inj: FaultInjector::new(1, FaultConfig::none()),
        fault: &|_| None,
        restart_gw: &[],
    });
    assert!(s.engaged_all, "{s:#?}");
    assert_eq!(engaged(&s), [(1, true), (3, true), (5, true)]);
    assert_eq!(g.counters().drops.total(), 0, "{:?}", g.counters());
    assert_eq!(g.counters().stuck_detections, 0);
    assert!(o.load_cycles > 20, "{o:?}");
}

/// Random faults on GBX_SENSORS (30 % of the frames), every kind the receiver can see.
fn thirty_percent(seed: u64) -> (Outcome, GatewayCore, PlantSummary, FaultInjector) {
    run(Run {
        inj: random_faults(seed, &THIRTY_PERCENT),
        fault: &|_| None,
        restart_gw: &[],
    })
}

#[test]
fn thirty_percent_random_faults_never_load_from_bad_input_and_are_counted() {
    let mut total = 0;
    for seed in [0x5EED_0030u64, 0x5EED_0031] {
        let (o, g, s, inj) = thirty_percent(seed);
        let c = inj.counts();
        total += c.total();
        let d = g.counters().drops;
        assert_eq!(d.rx_wrong_length, c.get(FaultKind::WrongDlc), "{d:?} {c:?}");
        assert_eq!(
            d.rx_unknown,
            c.get(FaultKind::SpoofSa),
            "spoofed SA matches no pin"
        );
        assert_eq!(
            d.rx_bad_checksum,
            c.get(FaultKind::BitFlip) - inj.undetectable_flips(),
            "{d:?}"
        );
        assert!(
            d.rx_repeated_counter + d.rx_counter_window >= c.get(FaultKind::Duplicate),
            "{d:?} {c:?}"
        );
        assert!(
            d.rx_speed_too_high <= c.get(FaultKind::Implausible)
                && d.rx_speed_too_high + d.rx_counter_window >= c.get(FaultKind::Implausible),
            "{d:?} {c:?}"
        );
        assert!(o.load_cycles > 10, "{o:?}");
        eprintln!(
            "30 % seed {seed:#x}: {c:?}; gateway drops {d:?}; {o:?}; shifts {:?}",
            engaged(&s)
        );
    }
    assert!(total >= 400, "{total}");
}

#[test]
fn drop_bursts_and_single_drops_recover_and_shifts_complete() {
    // Single drops every 7th frame and 60 ms bursts every 500 ms.
    let f = |k: u64| {
        let burst = k % 50 >= 20 && k % 50 < 26;
        (burst || k % 7 == 3).then_some(FaultKind::Drop)
    };
    let (o, g, s, inj) = run(Run {
        inj: FaultInjector::new(2, FaultConfig::none()),
        fault: &|k| Some(f(k)),
        restart_gw: &[],
    });
    let drops = inj.counts().get(FaultKind::Drop);
    assert!(drops > 150, "{drops}");
    // Every burst is a stale-input safe entry.
    assert!(g.counters().safe_entries >= 14, "{:?}", g.counters());
    assert!(o.safe_cycles >= 14 * 3, "{o:?}");
    assert!(s.engaged_all, "shifts {:?}", engaged(&s));
}

#[test]
fn replayed_frames_never_become_inputs() {
    let (o, g, s, inj) = run(Run {
        inj: random_faults(7, &[(FaultKind::Replay, 0.2)]),
        fault: &|_| None,
        restart_gw: &[],
    });
    let replays = inj.counts().get(FaultKind::Replay);
    assert!(replays > 100, "{replays}");
    assert_eq!(o.accepted_old, 0, "a replayed frame became an input: {o:?}");
    let d = g.counters().drops;
    assert!(
        d.rx_counter_window + d.rx_repeated_counter >= replays,
        "{d:?}"
    );
    assert!(s.engaged_all, "shifts {:?}", engaged(&s));
}

#[test]
fn a_stuck_sensor_during_synchronization_is_detected_and_safe() {
    // Freeze the sensor payload from 3.2 s (the 1 → 3 upshift's synchronization) for 0.3 s.
    let f = |k: u64| (320..350).contains(&k).then_some(FaultKind::Stuck);
    let (o, g, _s, inj) = run(Run {
        inj: FaultInjector::new(4, FaultConfig::none()),
        fault: &|k| Some(f(k)),
        restart_gw: &[],
    });
    assert_eq!(inj.counts().get(FaultKind::Stuck), 30);
    eprintln!("stuck: {:?} {o:?}", g.counters());
    assert!(g.counters().stuck_detections >= 1, "{:?}", g.counters());
    assert!(o.stuck_safe_cycles >= 1, "{o:?}");
}

#[test]
fn a_gateway_restart_mid_shift_is_safe_and_later_shifts_complete() {
    // Down for 100 ms during the launch and during the 1 → 3 upshift.
    let (o, _g, s, _) = run(Run {
        inj: FaultInjector::new(6, FaultConfig::none()),
        fault: &|_| None,
        restart_gw: &[40, 330],
    });
    assert!(s.command_timeouts >= 2, "{s:#?}");
    assert_eq!(engaged(&s).last(), Some(&(5, true)), "{:?}", engaged(&s));
    assert!(o.load_cycles > 10, "{o:?}");
}
