#![no_main]
//! Fuzz target `pickle`: see `ipl::testing::fuzz::pickle`.
libfuzzer_sys::fuzz_target!(|data: &[u8]| ipl::testing::fuzz::pickle(data));
