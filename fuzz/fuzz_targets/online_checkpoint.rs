#![no_main]
//! Fuzz target `online_checkpoint`: see `ipl::testing::fuzz::online_checkpoint`.
libfuzzer_sys::fuzz_target!(|data: &[u8]| ipl::testing::fuzz::online_checkpoint(data));
