#![no_main]
//! Fuzz target `robomimic`: see `ipl::testing::fuzz::robomimic`.
libfuzzer_sys::fuzz_target!(|data: &[u8]| ipl::testing::fuzz::robomimic(data));
