//! Fuzzes `rlgp_fuzz_targets::scene`; its corpus is `../corpus/scene`.
#![no_main]
libfuzzer_sys::fuzz_target!(|data: &[u8]| rlgp_fuzz_targets::scene(data));
