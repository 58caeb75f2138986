//! libFuzzer target `cdr`: see slipmap_fuzzing::cdr.
#![no_main]

libfuzzer_sys::fuzz_target!(|data: &[u8]| slipmap_fuzzing::cdr(data));
