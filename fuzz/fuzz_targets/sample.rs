//! A study's `sample` block: the design generated and its laws applied,
//! inside an otherwise valid study.
#![no_main]

#[path = "common.rs"]
mod backlash_fuzz_common;

libfuzzer_sys::fuzz_target!(|data: &[u8]| backlash_fuzz_common::sample(data));
