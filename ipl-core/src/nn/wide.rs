//! Elementwise passes compiled for the CPU's widest vectors, chosen at run time.
//!
//! ipl is built for baseline x86-64 (SSE2: four floats per instruction) so that one binary
//! runs on any x86-64 CPU. The matmul kernel picks its AVX-512 or AVX2 code at run time; the
//! passes around it (bias, activation, their derivatives) do the same through [`wide_fn`]. The
//! code is the same scalar Rust either way, only the instructions differ, and elementwise IEEE
//! operations give the same bits at any vector width (Rust neither reassociates nor contracts
//! to FMA), so the results do not depend on the CPU (docs/performance.md).

/// Defines `fn name(args)` whose body is compiled three times, for AVX-512F, for AVX2 and for
/// the baseline, and runs the widest one this CPU has (checked once per call; the check reads
/// a cached flag).
macro_rules! wide_fn {
    ($(#[$attr:meta])* $vis:vis fn $name:ident($($arg:ident: $ty:ty),* $(,)?) $body:block) => {
        $(#[$attr])*
        $vis fn $name($($arg: $ty),*) {
            #[inline(always)]
            fn body($($arg: $ty),*) $body
            #[cfg(target_arch = "x86_64")]
            {
                #[target_feature(enable = "avx512f")]
                fn avx512($($arg: $ty),*) {
                    body($($arg),*)
                }
                #[target_feature(enable = "avx2")]
                fn avx2($($arg: $ty),*) {
                    body($($arg),*)
                }
                if std::is_x86_feature_detected!("avx512f") {
                    // SAFETY: this CPU has AVX-512F, checked on the line above.
                    return unsafe { avx512($($arg),*) };
                }
                if std::is_x86_feature_detected!("avx2") {
                    // SAFETY: this CPU has AVX2, checked on the line above.
                    return unsafe { avx2($($arg),*) };
                }
            }
            body($($arg),*)
        }
    };
}
pub(super) use wide_fn;
