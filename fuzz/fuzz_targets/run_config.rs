#![no_main]
//! Fuzz target `run_config`: see `ipl::testing::fuzz::run_config`.
libfuzzer_sys::fuzz_target!(|data: &[u8]| ipl::testing::fuzz::run_config(data));
