//! Fuzz target `lease_messages`: see `swarmstep_fuzz::lease_messages`.
#![no_main]

libfuzzer_sys::fuzz_target!(|data: &[u8]| {
    swarmstep_fuzz::lease_messages(data);
});
