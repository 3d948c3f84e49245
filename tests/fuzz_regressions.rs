//! Inputs found by fuzzing (fuzz/run.sh), kept as regressions. Each file in tests/fuzz_regressions/
//! is named `<target>-<what>` and must pass its fuzz target; the specific findings are also
//! asserted directly below.

use dogsync::fuzz_targets::TARGETS;
use dogsync_can::codec::{Codec, CodecError};
use dogsync_can::CanError;
use std::path::Path;

#[test]
fn every_saved_input_passes_its_target() {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/fuzz_regressions");
    let mut n = 0;
    for e in std::fs::read_dir(&dir).expect("tests/fuzz_regressions") {
        let p = e.expect("entry").path();
        let file = p.file_name().unwrap().to_string_lossy().to_string();
        let (target, f) = TARGETS
            .iter()
            .find(|(t, _)| file.starts_with(&format!("{t}-")))
            .unwrap_or_else(|| panic!("{file}: name does not start with a fuzz target"));
        let data = std::fs::read(&p).expect("read");
        let r = std::panic::catch_unwind(|| f(&data));
        assert!(r.is_ok(), "{file} fails fuzz target {target}");
        n += 1;
    }
    assert!(n >= 1, "no saved inputs");
}

/// Found by `dbc_parse`: a DBC with two messages of the same name loaded, and encoding by name
/// silently used the first one (the frame carried the other message's id). Now rejected, naming both.
#[test]
fn dbc_with_a_duplicate_message_name_is_rejected() {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/fuzz_regressions");
    let bytes = std::fs::read(dir.join("dbc_parse-duplicate-message-name")).unwrap();
    let text: String = bytes.iter().map(|&b| b as char).collect();
    let err = Codec::from_strs(&[("found.dbc", &text)]).unwrap_err();
    match err {
        CanError::Codec(CodecError::Duplicate { a, b, what }) => {
            assert!(
                a.contains("GBX_SENSORS") && b.contains("GBX_SENSORS"),
                "{a} / {b}"
            );
            assert_eq!(what, "the message name");
        }
        other => panic!("expected a duplicate-name error, got {other}"),
    }
    // The same two messages under distinct names load and encode with their own ids.
    let ok =
        "VERSION \"\"\nBS_:\nBU_: A\nBO_ 2365526144 M1: 8 A\n SG_ S : 0|16@1+ (1,0) [0|0] \"\" A\n\
              BO_ 2366679699 M2: 8 A\n SG_ S : 0|16@1+ (1,0) [0|0] \"\" A\n";
    let mut c = Codec::from_strs(&[("ok.dbc", ok)]).expect("distinct names load");
    assert_eq!(
        c.encode("M2", &[("S", 1.0)]).unwrap().id(),
        2366679699 & 0x1FFF_FFFF
    );
    assert_eq!(
        c.encode("M1", &[("S", 1.0)]).unwrap().id(),
        2365526144 & 0x1FFF_FFFF
    );
}

/// A message with two signals of one name is rejected too (encode/decode by name would be ambiguous).
#[test]
fn dbc_with_a_duplicate_signal_name_is_rejected() {
    let t = "VERSION \"\"\nBS_:\nBU_: A\nBO_ 256 M: 8 A\n SG_ S : 0|8@1+ (1,0) [0|0] \"\" A\n\
             SG_ S : 8|8@1+ (1,0) [0|0] \"\" A\n";
    match Codec::from_strs(&[("x.dbc", t)]) {
        Err(CanError::Codec(CodecError::Duplicate { what, .. })) => {
            assert_eq!(what, "the signal name")
        }
        Err(e) => panic!("wrong error {e}"),
        Ok(_) => {
            // can-dbc may itself merge or reject duplicates; either way it must not load twice.
            panic!("duplicate signal names loaded")
        }
    }
}

/// Found by `daemon_config` (10 M run, after 6.35 M executions): an override variable named
/// `DOGSYNC__VE3166[183183632]` made the `config` crate read the name as a path with an array
/// subscript and allocate 183 M elements (libFuzzer: out of memory at 2 GB; a second input took
/// 19 s). Both saved inputs now load in well under a second, and the refusal names the variable.
#[test]
fn daemon_config_override_with_a_subscript_is_refused_without_allocating() {
    use dogsync::daemon::config::{from_sources, GatewayConfig, MemoryFiles};
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/fuzz_regressions");
    for name in [
        "daemon_config-env-subscript-oom",
        "daemon_config-env-subscript-slow",
    ] {
        let data = std::fs::read(dir.join(name)).unwrap();
        let t0 = std::time::Instant::now();
        (TARGETS
            .iter()
            .find(|(t, _)| *t == "daemon_config")
            .unwrap()
            .1)(&data);
        assert!(
            t0.elapsed().as_secs_f64() < 1.0,
            "{name}: {:?}",
            t0.elapsed()
        );
    }
    let mut env = std::collections::BTreeMap::new();
    env.insert("DOGSYNC__VE3166[183183632]".to_string(), "1".to_string());
    let origin = Path::new(env!("CARGO_MANIFEST_DIR")).join("config/gateway.toml");
    let text = std::fs::read_to_string(&origin).unwrap();
    let files = std::sync::Arc::new(MemoryFiles::default());
    let err = from_sources::<GatewayConfig>(&text, &origin, env, files)
        .unwrap_err()
        .to_string();
    assert!(
        err.contains("environment \"DOGSYNC__VE3166[183183632]\": not a configuration override"),
        "{err}"
    );
}

/// The same `config` crate path-expression allocation through the gearbox parameter loader: a
/// quoted top-level key `"x[183183632]"` tried to allocate 17.5 GB and aborted. Now an error
/// naming the key, at once.
#[test]
fn params_top_level_key_with_a_subscript_is_refused_without_allocating() {
    let text = format!(
        "\"x[183183632]\" = 1\n{}",
        dogsync_physics::params::DEFAULT_TOML
    );
    let t0 = std::time::Instant::now();
    let err = dogsync_physics::params::Params::from_toml_str(&text, "found.toml")
        .unwrap_err()
        .to_string();
    assert!(t0.elapsed().as_secs_f64() < 1.0, "{:?}", t0.elapsed());
    assert!(
        err.contains("found.toml") && err.contains("x[183183632]"),
        "{err}"
    );
    // a key with a '.' or '-' is refused too; the repository's file still loads
    assert!(dogsync_physics::params::Params::from_toml_str("\"a.b\" = 1", "f").is_err());
    dogsync_physics::params::Params::from_toml_str(dogsync_physics::params::DEFAULT_TOML, "ok")
        .unwrap();
}
