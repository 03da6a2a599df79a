//! Fuzzes `rlgp_fuzz_targets::requests`; its corpus is `../corpus/requests`.
#![no_main]
libfuzzer_sys::fuzz_target!(|data: &[u8]| rlgp_fuzz_targets::requests(data));
