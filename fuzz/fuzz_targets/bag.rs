//! libFuzzer target `bag`: see slipmap_fuzzing::bag.
#![no_main]

libfuzzer_sys::fuzz_target!(|data: &[u8]| slipmap_fuzzing::bag(data));
