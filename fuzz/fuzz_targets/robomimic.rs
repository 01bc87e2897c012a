#![no_main]
//! Fuzz target `robomimic`: see `ipl::testing::fuzz::robomimic`, under the memory limit of `ipl data`.
libfuzzer_sys::fuzz_target!(
    init: ipl::testing::fuzz::limit_memory(),
    |data: &[u8]| ipl::testing::fuzz::robomimic(data)
);
