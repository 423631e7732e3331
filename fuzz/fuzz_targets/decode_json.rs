//! Fuzz target `decode_json`: see `server/tests/fuzz/harness.rs` for what it checks.
#![no_main]

#[path = "../../server/tests/fuzz/harness.rs"]
mod harness;

use std::sync::OnceLock;

libfuzzer_sys::fuzz_target!(|data: &[u8]| {
    static H: OnceLock<harness::Harness> = OnceLock::new();
    H.get_or_init(harness::Harness::new).run("decode_json", data);
});
