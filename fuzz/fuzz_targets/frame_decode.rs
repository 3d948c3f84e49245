#![no_main]
// Entry shared with the stable tier (tests/fuzz_stable.rs): dogsync_fuzz_targets::frame_decode.
libfuzzer_sys::fuzz_target!(|data: &[u8]| dogsync_fuzz_targets::frame_decode(data));
