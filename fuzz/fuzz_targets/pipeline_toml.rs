#![no_main]
libfuzzer_sys::fuzz_target!(|data: &[u8]| uada::fuzzing::pipeline_toml(data));
