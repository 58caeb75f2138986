//! libFuzzer target `ros_args`: see slipmap_fuzzing::ros_args.
#![no_main]

libfuzzer_sys::fuzz_target!(|data: &[u8]| slipmap_fuzzing::ros_args(data));
