//! See fmrl_e2e::fuzz_checks::dataset_file (tests/src/fuzz_checks.rs).
#![no_main]

libfuzzer_sys::fuzz_target!(|data: &[u8]| fmrl_e2e::fuzz_checks::dataset_file(data));
