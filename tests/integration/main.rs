//! The integration tests: one binary, one module per area (`cargo test --release --test
//! integration cli::` runs one area). One binary because each test binary links the library and
//! its dependencies again: with the library, 29 test binaries took 165 s to build on this
//! machine (2 cores), these two 99 s. `tests/hostile_limits.rs` stays a binary of its own: it
//! reads its process's peak memory, which tests running beside it in the same process would share.
mod connectivity_common;
mod metrics_common;
mod support;

mod bench;
mod cli;
mod codec;
mod compare_claim;
mod compare_sample;
mod connectivity_data;
mod connectivity_roundtrip;
mod convert_tools;
mod deblock_data;
mod deblock_synthetic;
mod encode_memory;
mod fallback_tools;
mod gltf_data;
mod gltf_errors;
mod gltf_synthetic;
mod golden;
mod hostile_cli;
mod hostile_fuzz;
mod hostile_geometry;
mod main_job;
mod metrics_bench;
mod metrics_reference;
mod rate_control;
mod render;
mod reorder;
mod seq_read;
mod threejs;
mod tools_harness;
