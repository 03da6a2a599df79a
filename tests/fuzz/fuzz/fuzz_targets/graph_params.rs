//! Fuzzes `rlgp_fuzz_targets::graph_params`; its corpus is `../corpus/graph_params`.
#![no_main]
libfuzzer_sys::fuzz_target!(|data: &[u8]| rlgp_fuzz_targets::graph_params(data));
