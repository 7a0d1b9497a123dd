//! What a results folder holds as JSON, read back: `study.json` by the
//! table commands, a shard's `manifest.json` by `merge`, `.parts/run.json`
//! by `--resume`. The input's first byte chooses which.
#![no_main]

#[path = "common.rs"]
mod backlash_fuzz_common;

libfuzzer_sys::fuzz_target!(|data: &[u8]| backlash_fuzz_common::readback(data));
