//! The lockstep driver: one world, its brains, the signal log and the recorded history.
