#![no_main]
libfuzzer_sys::fuzz_target!(|data: &[u8]| abs_hil_fuzz::scenario(data));
