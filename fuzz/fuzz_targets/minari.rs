#![no_main]
//! Fuzz target `minari`: see `ipl::testing::fuzz::minari`, under the memory limit of `ipl data`.
libfuzzer_sys::fuzz_target!(
    init: ipl::testing::fuzz::limit_memory(),
    |data: &[u8]| ipl::testing::fuzz::minari(data)
);
