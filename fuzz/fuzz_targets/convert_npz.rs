#![no_main]
libfuzzer_sys::fuzz_target!(|data: &[u8]| uada::fuzzing::convert(uada::data::convert::Format::Npz, data));
