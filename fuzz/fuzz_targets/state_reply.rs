//! Fuzz target `state_reply`: see `swarmstep_fuzz::state_reply`.
#![no_main]

libfuzzer_sys::fuzz_target!(|data: &[u8]| {
    swarmstep_fuzz::state_reply(data);
});
