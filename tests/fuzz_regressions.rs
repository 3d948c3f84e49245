//! Inputs found by fuzzing (fuzz/run.sh), kept as regressions. Each file in tests/fuzz_regressions/
//! is named `<target>-<what>` and must pass its fuzz target; the specific findings are also
//! asserted directly below.

use dogsync_can::codec::{Codec, CodecError};
use dogsync_can::CanError;
use dogsync_fuzz_targets::TARGETS;
use std::path::Path;

/// Bytes allocated by the calling thread: the subscript findings below are judged by what a load
/// allocates (they allocated hundreds of MB to GB), not by how long it takes.
mod allocated {
    use std::alloc::{GlobalAlloc, Layout, System};
    use std::cell::Cell;

    pub struct Counting;

    thread_local! {
        static BYTES: Cell<u64> = const { Cell::new(0) };
    }

    fn add(n: usize) {
        let _ = BYTES.try_with(|b| b.set(b.get().saturating_add(n as u64)));
    }

    unsafe impl GlobalAlloc for Counting {
        unsafe fn alloc(&self, l: Layout) -> *mut u8 {
            add(l.size());
            System.alloc(l)
        }
        unsafe fn alloc_zeroed(&self, l: Layout) -> *mut u8 {
            add(l.size());
            System.alloc_zeroed(l)
        }
        unsafe fn realloc(&self, p: *mut u8, l: Layout, new_size: usize) -> *mut u8 {
            add(new_size.saturating_sub(l.size()));
            System.realloc(p, l, new_size)
        }
        unsafe fn dealloc(&self, p: *mut u8, l: Layout) {
            System.dealloc(p, l)
        }
    }

    /// Run `f` and return its result with the bytes it allocated on this thread.
    pub fn by<R>(f: impl FnOnce() -> R) -> (R, u64) {
        let before = BYTES.with(|b| b.get());
        let r = f();
        (r, BYTES.with(|b| b.get()) - before)
    }
}

#[global_allocator]
static ALLOCATOR: allocated::Counting = allocated::Counting;

/// Most a configuration or parameter load may allocate (the repository's files take well under 1 MB).
const LOAD_BYTES_LIMIT: u64 = 64 << 20;

#[test]
fn the_allocation_count_sees_an_allocation() {
    let (v, n) = allocated::by(|| vec![1u8; 1 << 20]);
    assert_eq!(v.len(), 1 << 20);
    assert!(n >= 1 << 20, "{n} bytes counted for a 1 MiB vector");
}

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
/// subscript and allocate 183 M elements (libFuzzer: out of memory at 2 GB; a second input, a
/// subscript of 6.9 M, took 19 s). Both saved inputs now load allocating at most a few MB, and the
/// refusal names the variable.
#[test]
fn daemon_config_override_with_a_subscript_is_refused_without_allocating() {
    use dogsync::daemon::config::{from_sources, GatewayConfig, MemoryFiles};
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/fuzz_regressions");
    for name in [
        "daemon_config-env-subscript-oom",
        "daemon_config-env-subscript-slow",
    ] {
        let data = std::fs::read(dir.join(name)).unwrap();
        let target = TARGETS
            .iter()
            .find(|(t, _)| *t == "daemon_config")
            .unwrap()
            .1;
        let ((), bytes) = allocated::by(|| target(&data));
        assert!(bytes < LOAD_BYTES_LIMIT, "{name}: {bytes} bytes allocated");
    }
    let mut env = std::collections::BTreeMap::new();
    env.insert("DOGSYNC__VE3166[183183632]".to_string(), "1".to_string());
    let origin = Path::new(env!("CARGO_MANIFEST_DIR")).join("config/gateway.toml");
    let text = std::fs::read_to_string(&origin).unwrap();
    let files = std::sync::Arc::new(MemoryFiles::default());
    let (r, bytes) =
        allocated::by(|| from_sources::<GatewayConfig>(&text, &origin, env.clone(), files.clone()));
    let err = r.unwrap_err().to_string();
    assert!(bytes < LOAD_BYTES_LIMIT, "{bytes} bytes allocated");
    assert!(
        err.contains("environment \"DOGSYNC__VE3166[183183632]\": not a configuration override"),
        "{err}"
    );
    // the same subscript as a quoted top-level key of the file: an unknown field
    let keyed = format!("\"x[183183632]\" = 1\n{text}");
    let (r, bytes) = allocated::by(|| {
        from_sources::<GatewayConfig>(&keyed, &origin, Default::default(), files.clone())
    });
    let err = r.unwrap_err().to_string();
    assert!(bytes < LOAD_BYTES_LIMIT, "{bytes} bytes allocated");
    assert!(err.contains("unknown field `x[183183632]`"), "{err}");
}

/// The same `config` crate path-expression allocation through the gearbox parameter loader: a
/// quoted top-level key `"x[183183632]"` tried to allocate 17.5 GB and aborted. Now an error
/// naming the key, before anything of that size is allocated.
#[test]
fn params_top_level_key_with_a_subscript_is_refused_without_allocating() {
    let text = format!(
        "\"x[183183632]\" = 1\n{}",
        dogsync_physics::params::DEFAULT_TOML
    );
    let (r, bytes) = allocated::by(|| {
        dogsync_physics::params::Params::from_toml_str(&text, "found.toml")
            .map(|_| ())
            .map_err(|e| dogsync_base::error::Chain(&e).to_string())
    });
    let err = r.unwrap_err();
    assert!(bytes < LOAD_BYTES_LIMIT, "{bytes} bytes allocated");
    assert!(
        err.contains("found.toml") && err.contains("x[183183632]"),
        "{err}"
    );
    // a key with a '.' or '-' is refused too; the repository's file still loads
    assert!(dogsync_physics::params::Params::from_toml_str("\"a.b\" = 1", "f").is_err());
    dogsync_physics::params::Params::from_toml_str(dogsync_physics::params::DEFAULT_TOML, "ok")
        .unwrap();
}
