//! `dogsync replay LOG --offline --json` (see `cli::replay`): re-run the pressure observer and the
//! synchronizer on the recorded inputs, as fast as possible, time from the log; compare.

use super::curves::{load_or_generate, load_params};
use anyhow::{bail, Context};
use dogsync::replay::offline::Offline;
use dogsync_can::candump::ReadOptions;
use dogsync_sync::baselines;

pub fn run(a: &super::replay::Args) -> anyhow::Result<()> {
    let p = load_params(a.params.as_deref())?;
    let (lut, origin) = load_or_generate(&p, a.lut.as_deref(), &a.lut_dir)?;
    let Some(ctl) = baselines::by_name(&a.algorithm, &p, &lut, a.rig)? else {
        bail!(
            "unknown algorithm {:?}; use one of {}",
            a.algorithm,
            baselines::ALGORITHMS.join(", ")
        );
    };
    let mut codec = crate::cli::decode::load_codec(&a.dbc, &[])?;
    let opts = ReadOptions {
        strict: a.strict,
        max_line: a.max_line,
    };
    let mut reader = super::logs::open(&a.log, opts.strict, opts.max_line, &a.channels)?;
    let started = std::time::Instant::now();
    let mut off = Offline::new(&mut codec, ctl, &p.pneumatics)?;
    for (k, rec) in reader.by_ref().enumerate() {
        let rec = rec.with_context(|| format!("reading {}", a.log.display()))?;
        let Some(t) = rec.t else {
            bail!(
                "{}: frame {} has no timestamp; offline replay needs candump -l/-L (or -t a) logs",
                a.log.display(),
                k + 1
            );
        };
        off.feed_on(t, Some(rec.iface.as_str()), &rec.frame);
    }
    let r = off.finish();
    let took = started.elapsed().as_secs_f64();
    let stats = reader.stats();
    if a.json {
        let mut v = serde_json::to_value(&r)?;
        v["took_s"] = took.into();
        v["malformed_lines"] = stats.skipped.into();
        v["algorithm"] = a.algorithm.clone().into();
        v["lut"] = origin.into();
        println!("{v}");
    } else {
        let d = &r.decisions;
        println!(
            "offline: {} frames, {} cycles ({}), {:.1} s of log in {:.3} s; decisions agree in {}/{} cycles (duty {}, enable {}, mode {}, phase {})",
            r.frames, r.cycles, r.cycle_source, r.log_span_s, took, d.all, d.compared, d.duty, d.dog_enable, d.sync_mode, d.sync_phase
        );
        if let Some(pc) = &r.observer_on_recorded_duty_vs_sensor {
            println!(
                "offline: observer on the recorded duty vs measured chamber pressure over {} cycles: RMS {:.2} kPa, max {:.2} kPa",
                pc.samples, pc.rms_kpa, pc.max_abs_kpa
            );
        }
        if let Some(pc) = &r.estimate_vs_sensor {
            println!(
                "offline: recomputed estimate vs measured chamber pressure over {} cycles: RMS {:.2} kPa, max {:.2} kPa",
                pc.samples, pc.rms_kpa, pc.max_abs_kpa
            );
        }
        match &r.first_divergence {
            Some(dv) => println!(
                "offline: first divergence at t = {:.3} s: {} recorded {} recomputed {}",
                dv.t, dv.signal, dv.recorded, dv.recomputed
            ),
            None => println!("offline: no divergence"),
        }
    }
    Ok(())
}
