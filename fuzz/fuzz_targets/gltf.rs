//! Fuzz target `gltf`: the checks of `cssm::fuzz_checks::check("gltf", _)` (see there).
#![no_main]

use cssm::fuzz_checks::{check, CountingAlloc};
use libfuzzer_sys::fuzz_target;

#[global_allocator]
static ALLOC: CountingAlloc = CountingAlloc;

fuzz_target!(|data: &[u8]| check("gltf", data));
