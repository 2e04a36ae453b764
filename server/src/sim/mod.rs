//! The arena on rapier3d: robots, sensors, targets, the chain and the reward. Sans-IO and
//! deterministic: no clock, no socket, no unseeded randomness.
