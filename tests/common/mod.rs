//! Helpers shared by the integration tests (`mod common;` in each).
#![allow(dead_code)]

mod kit;
#[allow(unused_imports)]
pub use kit::*;

use serde_json::Value;
use std::ffi::OsStr;
use std::process::Command;

/// Run the built `dogsync` with `args` in the repository root (`NO_COLOR=1`, `RUST_LOG=info`, no
/// `RUST_BACKTRACE`): exit code (-1 when killed by a signal), stdout, stderr.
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
