//! Fuzzes `rlgp_fuzz_targets::rai`; its corpus is `../corpus/rai`.
#![no_main]
libfuzzer_sys::fuzz_target!(|data: &[u8]| rlgp_fuzz_targets::rai(data));
