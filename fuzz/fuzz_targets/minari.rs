#![no_main]
//! Fuzz target `minari`: see `ipl::testing::fuzz::minari`.
libfuzzer_sys::fuzz_target!(|data: &[u8]| ipl::testing::fuzz::minari(data));
