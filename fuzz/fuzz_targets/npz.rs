#![no_main]
//! Fuzz target `npz`: see `ipl::testing::fuzz::npz`.
libfuzzer_sys::fuzz_target!(|data: &[u8]| ipl::testing::fuzz::npz(data));
