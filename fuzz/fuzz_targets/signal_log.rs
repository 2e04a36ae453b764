//! Fuzz target `signal_log`: see `swarmstep_fuzz::signal_log`.
#![no_main]

libfuzzer_sys::fuzz_target!(|data: &[u8]| {
    swarmstep_fuzz::signal_log(data);
});
