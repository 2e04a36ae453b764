//! Fuzz target `frame_batch`: see `swarmstep_fuzz::frame_batch`.
#![no_main]

libfuzzer_sys::fuzz_target!(|data: &[u8]| {
    swarmstep_fuzz::frame_batch(data);
});
