#![no_main]
//! Fuzz target `d4rl`: see `ipl::testing::fuzz::d4rl`.
libfuzzer_sys::fuzz_target!(|data: &[u8]| ipl::testing::fuzz::d4rl(data));
