#![no_main]
//! Fuzz target `d4rl`: see `ipl::testing::fuzz::d4rl`, under the memory limit of `ipl data`.
libfuzzer_sys::fuzz_target!(
    init: ipl::testing::fuzz::limit_memory(),
    |data: &[u8]| ipl::testing::fuzz::d4rl(data)
);
