"""Tests of the simulator brains (Brian2, NEST): run by naming this folder."""
