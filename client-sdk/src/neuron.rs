//! The Izhikevich neuron of MODEL.md §2: its constants, resting point and one forward-Euler step.
//!
//! The network integrates its neurons four at a time (see `network`), with exactly the
//! operations of [`Izhikevich::euler`] in the same order on each lane; a test steps the plain
//! one-neuron-at-a-time integration built on [`Izhikevich::step`] beside it and compares every
//! bit.

use swarmstep_proto::BrainParams;

/// The constants of the printed equation `v' = 0.04v² + 5v + 140 − u + I`, `u' = a(bv − u)`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Izhikevich {
    pub a: f64,
    pub b: f64,
    pub c: f64,
    pub d: f64,
    /// Spike cut-off (mV), checked after both updates.
    pub v_peak: f64,
    /// Euler step (ms).
    pub dt: f64,
    /// Lowest membrane potential (mV): see `BrainParams::v_floor`.
    pub v_floor: f64,
}

impl Izhikevich {
    pub fn from_params(p: &BrainParams) -> Self {
        Izhikevich {
            a: p.izh_a,
            b: p.izh_b,
            c: p.izh_c,
            d: p.izh_d,
            v_peak: p.v_peak,
            dt: p.dt_ms,
            v_floor: p.v_floor,
        }
    }

    /// Total current above which the neuron has no resting point and fires tonically:
    /// `(5 − b)² / 0.16 − 140` = 22.5625 for b = −0.1.
    pub fn rheobase(&self) -> f64 {
        swarmstep_proto::brain::rheobase(self.b)
    }

    /// The stable resting point `(v*, u*)` for a constant total current `i`:
    /// `v* = (−(5 − b) − √((5 − b)² − 0.16 (140 + i))) / 0.08`, `u* = b v*`.
    ///
    /// Above the rheobase there is no resting point (the neuron fires tonically); it then starts
    /// from the post-spike reset `v = c`, `u = b c`, the state it keeps returning to.
    pub fn resting_state(&self, i: f64) -> (f64, f64) {
        let k = 5.0 - self.b;
        let disc = k * k - 0.16 * (140.0 + i);
        let v = if disc >= 0.0 {
            (-k - libm::sqrt(disc)) / 0.08
        } else {
            self.c
        };
        (v, self.b * v)
    }

    /// The Euler update without the spike check: `(v', u')` from `(v, u)` with total current
    /// `i` — v first (floored at `v_floor`), then u with the new v. The network's window does
    /// these operations, in this order, on four lanes at a time (`network::euler`).
    ///
    /// The floor is `if v' > v_floor { v' } else { v_floor }`, which is `f64::max(v', v_floor)`
    /// for every `v'` (a NaN gives the floor) whenever the floor is not a zero (validation keeps
    /// it below `izh_c`; the default is −100), and is a single `maxpd` on x86, where
    /// `f64::max` needs three instructions to handle a NaN in either operand.
    #[inline(always)]
    pub fn euler(&self, v: f64, u: f64, i: f64) -> (f64, f64) {
        let nv = v + self.dt * (0.04 * v * v + 5.0 * v + 140.0 - u + i);
        let nv = if nv > self.v_floor { nv } else { self.v_floor };
        let nu = u + self.dt * self.a * (self.b * nv - u);
        (nv, nu)
    }

    /// One Euler step with total current `i` ([`Izhikevich::euler`]); a spike when
    /// `v ≥ v_peak` after both updates, with reset `v ← c`, `u ← u + d`. Returns whether it
    /// spiked.
    #[inline(always)]
    pub fn step(&self, v: &mut f64, u: &mut f64, i: f64) -> bool {
        let (nv, nu) = self.euler(*v, *u, i);
        if nv >= self.v_peak {
            *v = self.c;
            *u = nu + self.d;
            true
        } else {
            *v = nv;
            *u = nu;
            false
        }
    }

    /// Spikes of one isolated neuron with bias `bias` and constant input `input` over `ms`,
    /// starting from the resting point of its bias: the protocol of MODEL.md §2's reference
    /// figures.
    pub fn count_spikes(&self, bias: f64, input: f64, ms: f64) -> u32 {
        let (mut v, mut u) = self.resting_state(bias);
        let steps = (ms / self.dt).round() as usize;
        let mut n = 0;
        for _ in 0..steps {
            n += u32::from(self.step(&mut v, &mut u, bias + input));
        }
        n
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn paper() -> Izhikevich {
        Izhikevich::from_params(&BrainParams::default())
    }

    #[test]
    fn rheobase_is_22_56() {
        // (5.1² / 0.16 − 140 = 22.5625, up to the rounding of 5.1 in binary.)
        assert!((paper().rheobase() - 22.5625).abs() < 1e-12);
        // Just below it the neuron rests, just above it it fires.
        assert_eq!(paper().count_spikes(22.56, 0.0, 1000.0), 0);
        assert!(paper().count_spikes(22.6, 0.0, 1000.0) > 0);
    }

    #[test]
    fn resting_point_is_a_fixed_point() {
        let n = paper();
        for bias in [0.0, 14.0, 20.0, 22.0] {
            let (v0, u0) = n.resting_state(bias);
            let (mut v, mut u) = (v0, u0);
            n.step(&mut v, &mut u, bias);
            assert!(
                (v - v0).abs() < 1e-9 && (u - u0).abs() < 1e-9,
                "bias {bias}: {v0} → {v}"
            );
        }
        // Above the rheobase: the reset state.
        assert_eq!(n.resting_state(30.0), (-55.0, 5.5));
    }

    /// MODEL.md §2's reference figures: spikes in 300 ms from the bias's resting point.
    #[test]
    fn reference_spike_counts() {
        let n = paper();
        let cases = [
            (20.0, 8.0, 8),
            (22.0, 8.0, 10),
            (20.0, 3.0, 2),
            (18.0, 6.0, 3),
            (14.0, 8.5, 0),
            (14.0, 10.0, 3),
            (22.0, 0.0, 0),
            (20.0, 0.0, 0),
        ];
        for (bias, input, want) in cases {
            assert_eq!(
                n.count_spikes(bias, input, 300.0),
                want,
                "bias {bias}, I_in {input}"
            );
        }
    }
}
