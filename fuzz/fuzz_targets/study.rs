//! A study file: parsed, resolved into a plan (every case's gun checked)
//! and its first cases expanded. Any input gives a plan or an error.
#![no_main]

#[path = "common.rs"]
mod backlash_fuzz_common;

libfuzzer_sys::fuzz_target!(|data: &[u8]| backlash_fuzz_common::study(data));
