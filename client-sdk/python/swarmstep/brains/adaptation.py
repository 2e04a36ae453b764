"""Threshold adaptation (MODEL.md §4, client-sdk/src/adaptation.rs): the module biases `B_k`,
the eligibility traces of the threshold-adaptation neurons T_aN_k, and how a reward or
punishment signal changes them under each `adaptation_rule` and `inactivation`.

Invariant: the Rust `Adaptation` operation for operation (the same sums in the same order, the
same clamping), so the biases and traces are its bits.
"""

from __future__ import annotations

import struct

from .params import Params, unhandled


class Adaptation:
    """Module biases `B_k` and T_aN eligibility traces (`adaptation.rs`), operation for
    operation, under each `adaptation_rule` and `inactivation`."""

    def __init__(self, p: Params, colours: int):
        self.p = p
        self.bias = [p.bias_init] * colours
        self.eligibility = [0.0] * colours

    def on_target_spike(self, k: int) -> None:
        """A spike of module k's TLC or TRC: charges T_aN_k (under `inactivation: module`
        only while the module is not inactivated, `B_k > i_ina`)."""
        inactivation = self.p.inactivation
        if inactivation == "vision":
            charges = True
        elif inactivation == "module":
            charges = self.bias[k] > self.p.i_ina
        else:
            unhandled(inactivation)
        if charges:
            self.eligibility[k] += self.p.tan_charge

    def charged(self, k: int) -> bool:
        return self.eligibility[k] > self.p.tan_threshold

    def apply_signal(self, r: float) -> bool:
        """One signal r: each charged module adds `r·ΔV_D` to its own bias and `r·other` to
        every other one (`other` = ΔV_H under `paper`, −ΔV_D/(n − 1) under `balanced`; `none`
        changes nothing), summed in colour order, scaled by g_A, clamped; traces cleared.
        Returns whether a bias changed."""
        p, n = self.p, len(self.bias)
        rule = p.adaptation_rule
        if rule == "none":
            self.eligibility = [0.0] * n
            return False
        if rule == "balanced":
            other = -p.delta_vd / float(n - 1) if n > 1 else 0.0
        elif rule == "paper":
            other = p.delta_vh
        elif rule == "team":
            raise AssertionError("`team` reaches no brain (params.NOT_IMPLEMENTED)")
        else:
            unhandled(rule)
        delta = [0.0] * n
        anyc = False
        for j in range(n):
            if not self.charged(j):
                continue
            anyc = True
            for k in range(n):
                delta[k] += r * p.delta_vd if k == j else r * other
        changed = False
        if anyc:
            for k in range(n):
                nb = min(max(self.bias[k] + p.g_a * delta[k], p.bias_min), p.bias_max)
                changed |= struct.pack("<d", nb) != struct.pack("<d", self.bias[k])
                self.bias[k] = nb
        self.eligibility = [0.0] * n
        return changed

    def end_step(self) -> None:
        if self.p.tan_decay != 1.0:
            self.eligibility = [e * self.p.tan_decay for e in self.eligibility]
