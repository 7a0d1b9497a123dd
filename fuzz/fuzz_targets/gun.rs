//! A gun file and `--set` values: the overrides merged onto the preset and
//! validated, as `--gun FILE` and `--set KEY=VALUE` take them.
#![no_main]

#[path = "common.rs"]
mod backlash_fuzz_common;

libfuzzer_sys::fuzz_target!(|data: &[u8]| backlash_fuzz_common::gun(data));
