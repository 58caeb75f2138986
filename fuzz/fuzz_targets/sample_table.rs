//! libFuzzer target `sample_table`: see slipmap_fuzzing::sample_table.
#![no_main]

libfuzzer_sys::fuzz_target!(|data: &[u8]| slipmap_fuzzing::sample_table(data));
