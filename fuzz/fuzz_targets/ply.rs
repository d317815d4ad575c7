//! Fuzz target `ply`: the checks of `cssm::fuzz_checks::check("ply", _)` (see there).
#![no_main]

use cssm::fuzz_checks::{check, CountingAlloc};
use libfuzzer_sys::fuzz_target;

#[global_allocator]
static ALLOC: CountingAlloc = CountingAlloc;

fuzz_target!(|data: &[u8]| check("ply", data));
