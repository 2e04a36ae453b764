//! Fuzz target `attach_messages`: see `swarmstep_fuzz::attach_messages`.
#![no_main]

libfuzzer_sys::fuzz_target!(|data: &[u8]| {
    swarmstep_fuzz::attach_messages(data);
});
