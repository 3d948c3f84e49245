#![no_main]
// Entry shared with the stable tier (tests/fuzz_stable.rs): dogsync_fuzz_targets::candump_line.
libfuzzer_sys::fuzz_target!(|data: &[u8]| dogsync_fuzz_targets::candump_line(data));
