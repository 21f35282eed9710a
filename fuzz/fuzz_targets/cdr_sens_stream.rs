#![no_main]
libfuzzer_sys::fuzz_target!(|data: &[u8]| tactile_fuzz::cdr_sens_stream(data));
