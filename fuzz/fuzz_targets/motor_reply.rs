//! Fuzz target `motor_reply`: see `swarmstep_fuzz::motor_reply`.
#![no_main]

libfuzzer_sys::fuzz_target!(|data: &[u8]| {
    swarmstep_fuzz::motor_reply(data);
});
