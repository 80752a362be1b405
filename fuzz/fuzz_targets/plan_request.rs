#![no_main]

// Any answer is fine; a panic (or a crash) is the finding.
libfuzzer_sys::fuzz_target!(|data: &[u8]| {
    let _ = tisa_fuzz::plan_request(data);
});
