//! One path live / replay: the REAL gateway loop and the REAL plant loop in a closed loop over
//! in-memory buses under paused tokio time, the gateway recording both buses (`--record`). Then
//! 1. the recording replayed through a fresh `GatewayCore` reproduces every frame the gateway sent,
//!    byte for byte (counters and checksums included), in order: same input frames → same output;
//! 2. `replay --offline` (`replay::offline::Offline`) over the recording agrees in every cycle.
mod common;
use common::{committed_lut, opener, repo, thesis};
use dogsync::daemon::config::{self, GatewayConfig, PlantConfig};
use dogsync::daemon::gateway::core::GatewayCore;
use dogsync::daemon::gateway::cycle_loop::{Control, Options};
use dogsync::daemon::gateway::settings::CoreSettings;
use dogsync::daemon::notify::Notifier;
use dogsync::daemon::side::{Outbox, Side};
use dogsync::daemon::{gateway, plant};
use dogsync::replay::offline::Offline;
use dogsync_can::bus::VirtualBus;
use dogsync_can::candump::{self, ReadOptions};
use dogsync_can::frame::Frame;
use dogsync_can::logfmt::LogRecorder;
use dogsync_can::wire::{Msg, Wire};
use dogsync_can::Codec;
use dogsync_physics::params::{Params, Rig};
use dogsync_sync::Controller;
use std::collections::VecDeque;
use std::path::Path;
use std::sync::{Arc, Mutex};

fn controller(cfg: &GatewayConfig) -> Box<dyn Controller> {
    let p = Params::load(&cfg.files.gearbox_params).unwrap();
    thesis(&p, &committed_lut(&p), Rig::Vehicle)
}

/// Run gateway + plant (scenarios/launch_two_upshifts.toml, 8 s) and return the recording.
async fn live_recording(path: &Path) -> (gateway::cycle_loop::Summary, plant::cycle_loop::Report) {
    let gw_cfg: GatewayConfig =
        config::load_with_env(&repo("config/gateway.toml"), Default::default()).unwrap();
    let pl_cfg: PlantConfig =
        config::load_with_env(&repo("config/plant.toml"), Default::default()).unwrap();
    let v = VirtualBus::new("vcan0", 16384);
    let g = VirtualBus::new("vcan1", 16384);
    let w = Arc::new(Mutex::new(
        LogRecorder::create(path, Some(1 << 26)).unwrap(),
    ));
    let (gtx, grx) = tokio::sync::mpsc::channel(2);
    let prepared = gateway::cycle_loop::prepare(gw_cfg).unwrap();
    let opts = Options {
        config_path: None,
        record: Some(w),
        notifier: Notifier::from_env(),
        rx_arrival: false,
    };
    let gw = tokio::spawn(gateway::cycle_loop::run(
        prepared,
        opener(&v, &g),
        opts,
        grx,
    ));
    let (_ptx, prx) = tokio::sync::mpsc::channel(1);
    let plant =
        plant::cycle_loop::prepare(pl_cfg, Some(&repo("scenarios/launch_two_upshifts.toml")))
            .unwrap();
    let report = plant::cycle_loop::run(
        plant,
        opener(&v, &g),
        plant::cycle_loop::Options::default(),
        prx,
    )
    .await
    .unwrap();
    gtx.send(Control::Shutdown).await.unwrap();
    let summary = gw.await.unwrap().unwrap();
    (summary, report)
}

fn read(path: &Path) -> Vec<(std::time::Duration, String, Frame)> {
    let opts = ReadOptions {
        strict: true,
        ..Default::default()
    };
    candump::open(path, opts)
        .unwrap()
        .map(|r| {
            let r = r.unwrap();
            (r.t.unwrap(), r.iface.as_str().to_string(), r.frame)
        })
        .collect()
}

/// Did the gateway send this recorded frame (rather than receive it)?
fn sent_by_gateway(iface: &str, f: &Frame, w: &Wire) -> bool {
    (f.id() & 0xFF == 0x03) || (iface == "vcan1" && w.is_tc1(f))
}

#[tokio::test(start_paused = true)]
async fn live_run_equals_its_replay_frame_for_frame() {
    let dir = std::env::temp_dir().join(format!("dogsync-gw-det-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let path = dir.join("gw.log");
    let (summary, plant) = live_recording(&path).await;
    // The closed loop really shifted: every requested gear engaged.
    assert!(plant.summary.engaged_all, "{:?}", plant.summary);
    assert_eq!(
        summary.counters.drops.total(),
        0,
        "{:?}",
        summary.counters.drops
    );
    let rec = read(&path);
    let w = Wire::contract();
    let cmds: Vec<_> = rec
        .iter()
        .filter_map(|(_, i, f)| match w.decode(f) {
            Ok(Some(Msg::Cmd(c))) if i == "vcan1" => Some(c),
            _ => None,
        })
        .collect();
    // 8 s of cycles (801 with the one at 8.000 s, depending on which loop runs first) + the
    // shutdown frame; synchronizations commanded load and dog enable.
    assert!((801..=803).contains(&cmds.len()), "{}", cmds.len());
    assert!(cmds.iter().any(|c| c.duty_pct > 0.0));
    assert!(cmds.iter().any(|c| c.dog_enable == 1));
    assert!(cmds.last().unwrap().is_safe(), "shutdown");

    // 1. Frame for frame through a fresh core.
    let gw_cfg: GatewayConfig =
        config::load_with_env(&repo("config/gateway.toml"), Default::default()).unwrap();
    let mut core = GatewayCore::new(
        CoreSettings::from_config(&gw_cfg),
        Wire::contract(),
        controller(&gw_cfg),
    )
    .unwrap();
    let t0 = rec[0].0;
    let mut out = Outbox::new();
    core.start(std::time::Duration::ZERO, &mut out);
    let mut expect: VecDeque<(Side, Frame)> = out.drain(..).collect();
    // The gateway's last frame is the shutdown's safe GW_CSB_CMD (not a cycle).
    let last_sent = rec
        .iter()
        .rposition(|(_, i, f)| sent_by_gateway(i, f, &w))
        .unwrap();
    let mut matched = 0;
    for (k, (t, iface, f)) in rec.iter().enumerate() {
        let now = *t - t0;
        let side = if iface == "vcan0" {
            Side::Vehicle
        } else {
            Side::Gearbox
        };
        if k == last_sent {
            assert!(expect.is_empty(), "{expect:?}");
            core.safe_frames(now, &mut out);
            assert_eq!(out.len(), 1);
            assert_eq!(out[0], (side, *f), "the shutdown's safe frame");
            out.clear();
            matched += 1;
        } else if sent_by_gateway(iface, f, &w) {
            if expect.is_empty() && matches!(w.decode(f), Ok(Some(Msg::Cmd(_)))) {
                core.cycle(now, &mut out);
                expect.extend(out.drain(..));
            }
            let Some((s, e)) = expect.pop_front() else {
                panic!(
                    "frame {k} at {now:?}: the replay core has nothing to send for {iface} {f:?}"
                );
            };
            assert_eq!(
                (s, e),
                (side, *f),
                "frame {k} at {now:?}: replayed vs recorded"
            );
            matched += 1;
        } else {
            core.on_frame(now, side, f, &mut out);
            expect.extend(out.drain(..));
        }
    }
    assert!(expect.is_empty(), "{expect:?}");
    assert!(matched > 2400, "{matched}");
    assert_eq!(core.counters().drops.total(), 0);

    // 2. The offline replay agrees in every cycle.
    let mut codec = Codec::contract();
    let p = Params::load(&gw_cfg.files.gearbox_params).unwrap();
    let mut off = Offline::new(&mut codec, controller(&gw_cfg), &p.pneumatics).unwrap();
    for (t, iface, f) in &rec {
        off.feed_on(*t, Some(iface), f);
    }
    let r = off.finish();
    assert_eq!(r.cycle_source, "GW_CSB_CMD");
    assert_eq!(r.decisions.compared, cmds.len() as u64);
    // Every cycle agrees; the shutdown's safe frame is compared against a cycle's decision, which
    // is the safe command too once the vehicle is parked in gear at the end.
    assert_eq!(
        r.decisions.all, r.decisions.compared,
        "{:?}",
        r.first_divergence
    );
    assert_eq!(r.first_divergence, None);
    assert_eq!(r.dropped_inputs, 0);
    let e = r.estimate_recorded_vs_recomputed.unwrap();
    assert!(e.max_abs_kpa <= 0.025 + 1e-9, "{e:?}");
    let _ = std::fs::remove_dir_all(&dir);
}
