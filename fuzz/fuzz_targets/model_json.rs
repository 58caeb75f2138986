//! libFuzzer target `model_json`: see slipmap_fuzzing::model_json.
#![no_main]

libfuzzer_sys::fuzz_target!(|data: &[u8]| slipmap_fuzzing::model_json(data));
