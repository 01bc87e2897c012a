#![no_main]
//! Fuzz target `checkpoint`: see `ipl::testing::fuzz::checkpoint`.
libfuzzer_sys::fuzz_target!(|data: &[u8]| ipl::testing::fuzz::checkpoint(data));
