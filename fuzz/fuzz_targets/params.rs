//! libFuzzer target `params`: see slipmap_fuzzing::params.
#![no_main]

libfuzzer_sys::fuzz_target!(|data: &[u8]| slipmap_fuzzing::params(data));
