//! Fuzzes `rlgp_fuzz_targets::urdf`; its corpus is `../corpus/urdf`.
#![no_main]
libfuzzer_sys::fuzz_target!(|data: &[u8]| rlgp_fuzz_targets::urdf(data));
