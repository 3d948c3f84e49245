//! Helpers shared by the integration tests (`mod common;` in each).
#![allow(dead_code)]

mod kit;
#[allow(unused_imports)]
pub use kit::*;

use serde_json::Value;
use std::ffi::OsStr;
use std::process::Command;

/// Run the built `dogsync` with `args` in the repository root (`NO_COLOR=1`, `RUST_LOG=info`, neither
/// `RUST_BACKTRACE` nor `RUST_LIB_BACKTRACE`, so an error prints as a user sees it): exit code (-1 when
/// killed by a signal), stdout, stderr.
pub fn dogsync<I, S>(args: I) -> (i32, String, String)
where
    I: IntoIterator<Item = S>,
    S: AsRef<OsStr>,
{
    let out = Command::new(env!("CARGO_BIN_EXE_dogsync"))
        .args(args)
        .current_dir(env!("CARGO_MANIFEST_DIR"))
        .env("NO_COLOR", "1")
        .env("RUST_LOG", "info")
        .env_remove("RUST_BACKTRACE")
        .env_remove("RUST_LIB_BACKTRACE")
        .output()
        .unwrap();
    (
        out.status.code().unwrap_or(-1),
        String::from_utf8(out.stdout).unwrap(),
        String::from_utf8(out.stderr).unwrap(),
    )
}

/// [`dogsync`] that must succeed: its stdout and stderr.
pub fn dogsync_ok(args: &[&str]) -> (String, String) {
    let (code, out, err) = dogsync(args);
    assert_eq!(code, 0, "{args:?}: {err}");
    (out, err)
}

/// [`dogsync`] that must succeed and print one JSON value.
pub fn dogsync_json(args: &[&str]) -> Value {
    let (out, _) = dogsync_ok(args);
    serde_json::from_str(&out).unwrap_or_else(|e| panic!("{args:?}: {e}: {out}"))
}

/// A command line written as one string, split at white space (for arguments without spaces).
pub fn words(line: &str) -> Vec<&str> {
    line.split_whitespace().collect()
}

/// A path in the repository.
pub fn repo(p: &str) -> std::path::PathBuf {
    std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join(p)
}

/// `x` milliseconds.
pub fn ms(x: u64) -> std::time::Duration {
    std::time::Duration::from_millis(x)
}

/// The two in-memory buses of the contract, `vcan0` (vehicle) and `vcan1` (gearbox), each holding
/// up to `capacity` frames per receiver.
pub fn buses(capacity: usize) -> (dogsync_can::bus::VirtualBus, dogsync_can::bus::VirtualBus) {
    use dogsync_can::bus::VirtualBus;
    (
        VirtualBus::new("vcan0", capacity),
        VirtualBus::new("vcan1", capacity),
    )
}

/// The daemons' bus opener over the two in-memory buses: `vcan0` is `v`, `vcan1` is `g`, any other
/// name is closed.
pub fn opener(
    v: &dogsync_can::bus::VirtualBus,
    g: &dogsync_can::bus::VirtualBus,
) -> impl FnMut(&str) -> Result<dogsync_can::bus::MemoryBus, dogsync_can::bus::BusError> {
    use dogsync_can::bus::BusError;
    let (v, g) = (v.clone(), g.clone());
    move |iface: &str| match iface {
        "vcan0" => Ok(v.endpoint()),
        "vcan1" => Ok(g.endpoint()),
        other => Err(BusError::Closed(other.to_string())),
    }
}

/// A fault injector of `seed` that applies each of `kinds` with its probability.
pub fn random_faults(
    seed: u64,
    kinds: &[(dogsync_can::fault::FaultKind, f64)],
) -> dogsync_can::fault::FaultInjector {
    let mut cfg = dogsync_can::fault::FaultConfig::none();
    for &(k, p) in kinds {
        cfg = cfg.with(k, p).unwrap();
    }
    dogsync_can::fault::FaultInjector::new(seed, cfg)
}

/// Every kind of fault a receiver of GBX_SENSORS can see, in 30 % of the frames together.
pub const THIRTY_PERCENT: [(dogsync_can::fault::FaultKind, f64); 7] = {
    use dogsync_can::fault::FaultKind;
    [
        (FaultKind::Drop, 0.08),
        (FaultKind::Delay, 0.04),
        (FaultKind::Duplicate, 0.04),
        (FaultKind::BitFlip, 0.06),
        (FaultKind::WrongDlc, 0.03),
        (FaultKind::SpoofSa, 0.03),
        (FaultKind::Implausible, 0.02),
    ]
};
