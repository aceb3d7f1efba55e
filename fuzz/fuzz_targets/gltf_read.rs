//! Fuzz target `gltf_read`: see `coddyac_fuzz::gltf_read` for what it checks.
#![no_main]
libfuzzer_sys::fuzz_target!(|data: &[u8]| coddyac_fuzz::gltf_read(data));
