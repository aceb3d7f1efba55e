//! Fuzz target `roundtrip`: see `coddyac_fuzz::roundtrip` for what it checks.
#![no_main]
libfuzzer_sys::fuzz_target!(|data: &[u8]| coddyac_fuzz::roundtrip(data));
