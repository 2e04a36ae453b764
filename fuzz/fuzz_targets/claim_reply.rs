//! Fuzz target `claim_reply`: see `swarmstep_fuzz::claim_reply`.
#![no_main]

libfuzzer_sys::fuzz_target!(|data: &[u8]| {
    swarmstep_fuzz::claim_reply(data);
});
