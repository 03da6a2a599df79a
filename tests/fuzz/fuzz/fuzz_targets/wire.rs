//! Fuzzes `rlgp_fuzz_targets::wire`; its corpus is `../corpus/wire`.
#![no_main]
libfuzzer_sys::fuzz_target!(|data: &[u8]| rlgp_fuzz_targets::wire(data));
