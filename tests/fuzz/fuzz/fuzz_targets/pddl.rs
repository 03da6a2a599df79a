//! Fuzzes `rlgp_fuzz_targets::pddl`; its corpus is `../corpus/pddl`.
#![no_main]
libfuzzer_sys::fuzz_target!(|data: &[u8]| rlgp_fuzz_targets::pddl(data));
