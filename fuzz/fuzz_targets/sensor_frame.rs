//! Fuzz target `sensor_frame`: see `swarmstep_fuzz::sensor_frame`.
#![no_main]

libfuzzer_sys::fuzz_target!(|data: &[u8]| {
    swarmstep_fuzz::sensor_frame(data);
});
