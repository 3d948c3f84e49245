#![no_main]
// Entry shared with the stable tier (tests/fuzz_stable.rs): dogsync_fuzz_targets::daemon_config.
// The long libFuzzer runs clear bit 1 of the selector byte: the config "lives" in a directory
// without the referenced files, so every check runs but no DBC/parameter file is parsed (those
// have their own targets; loading them costs ~1 ms per input). The stable tier runs both.
libfuzzer_sys::fuzz_target!(|data: &[u8]| {
    let mut d = data.to_vec();
    if let Some(b) = d.first_mut() {
        *b &= !2;
    }
    dogsync_fuzz_targets::daemon_config(&d)
});
