//! Fuzz target `stream_decode`: see `coddyac_fuzz::stream_decode` for what it checks.
#![no_main]
libfuzzer_sys::fuzz_target!(|data: &[u8]| coddyac_fuzz::stream_decode(data));
