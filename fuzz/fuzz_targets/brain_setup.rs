//! Fuzz target `brain_setup`: see `swarmstep_fuzz::brain_setup`.
#![no_main]

libfuzzer_sys::fuzz_target!(|data: &[u8]| {
    swarmstep_fuzz::brain_setup(data);
});
