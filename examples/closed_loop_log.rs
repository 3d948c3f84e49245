//! Write the golden closed-loop candump fixture `tests/data/closed-loop.log` (bench rig with the
//! chamber pressure sensor, thesis synchronizer): a launch in gear 2 and an upshift 4 → 6, recorded
//! through the contract codec by `dogsync::replay::closed_loop` (the rig silent for 100 ms between the
//! two): the console's TC1 and the gearbox bus's contract messages.
//! `cargo run --release --example closed_loop_log [OUT]`
use dogsync::replay::closed_loop::{self, Episode};
use dogsync_physics::params::{rpm_to_rad_s, Params, Rig};
use dogsync_sync::curves::{generate, CurveSettings};
use dogsync_sync::synchronizer::Thesis;
use std::time::Duration;

pub fn episodes(p: &Params) -> Vec<Episode> {
    let g4 = p.gear(4).unwrap();
    vec![
        Episode::launch(2, 0.5, 3.0, 11),
        Episode::upshift(4, 6, rpm_to_rad_s(1800.0) / g4.total(), 0.5, 3.0, 12),
    ]
}

fn main() -> anyhow::Result<()> {
    let out = std::env::args()
        .nth(1)
        .unwrap_or_else(|| "tests/data/closed-loop.log".into());
    let p = Params::thesis();
    let lut = generate(&p, &[Rig::Bench], &CurveSettings::thesis(&p), &|_, _| {})?;
    let ctl = Box::new(Thesis::thesis(&p, &lut, Rig::Bench)?);
    let t0 = Duration::from_secs(1_702_468_800);
    let frames = closed_loop::run(&p, ctl, Rig::Bench, true, &episodes(&p), t0)?;
    // the fixture holds the console's TC1 on the vehicle bus and the gearbox bus's contract
    // messages (GBX_SENSORS, GBX_STATUS, GW_CSB_CMD, GW_SYNC_STATUS); the gateway's ETC1/ETC2,
    // address claim and forwarded TC1 copy are left out
    let kept: Vec<_> = frames
        .into_iter()
        .filter(|(_, iface, f)| match *iface {
            "vcan0" => f.id() == 0x0C01_0305,
            _ => matches!(
                f.id(),
                0x0CFF_1080 | 0x0CFF_1180 | 0x0CFF_2003 | 0x18FF_2103
            ),
        })
        .collect();
    let frames = kept;
    std::fs::write(&out, closed_loop::to_candump(&frames))?;
    println!("wrote {} frames to {out}", frames.len());
    Ok(())
}
