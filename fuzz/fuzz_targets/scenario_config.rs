//! Fuzz target `scenario_config`: see `swarmstep_fuzz::scenario_config`.
#![no_main]

libfuzzer_sys::fuzz_target!(|data: &[u8]| {
    swarmstep_fuzz::scenario_config(data);
});
