//! Fuzz target `decode_path`: see `coddyac_fuzz::decode_path` for what it checks.
#![no_main]
libfuzzer_sys::fuzz_target!(|data: &[u8]| coddyac_fuzz::decode_path(data));
