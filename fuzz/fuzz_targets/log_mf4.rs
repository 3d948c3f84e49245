#![no_main]
// Entry shared with the stable tier (tests/fuzz_stable.rs): dogsync::fuzz_targets::log_mf4.
libfuzzer_sys::fuzz_target!(|data: &[u8]| dogsync::fuzz_targets::log_mf4(data));
