//! Fuzz target `command_batch`: see `swarmstep_fuzz::command_batch`.
#![no_main]

libfuzzer_sys::fuzz_target!(|data: &[u8]| {
    swarmstep_fuzz::command_batch(data);
});
