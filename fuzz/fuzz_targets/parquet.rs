//! A Parquet table as the readers take it: `cases.parquet` of a results
//! folder read by rank, stats, sensitivity and plot, a shard's table read
//! by `merge`, and its row groups assembled into another table.
#![no_main]

#[path = "common.rs"]
mod backlash_fuzz_common;

libfuzzer_sys::fuzz_target!(|data: &[u8]| backlash_fuzz_common::parquet(data));
