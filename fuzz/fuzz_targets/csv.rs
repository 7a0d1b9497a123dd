//! A CSV table of numbers (a measured pressure, recoil force or record):
//! parsed and every column read, and as a gun's pressure table.
#![no_main]

#[path = "common.rs"]
mod backlash_fuzz_common;

libfuzzer_sys::fuzz_target!(|data: &[u8]| backlash_fuzz_common::csv(data));
