//! Threshold adaptation (MODEL.md §4): the module biases `B_k`, the eligibility traces of the
//! threshold-adaptation neurons T_aN_k, and how a reward or punishment signal changes them.

use swarmstep_proto::BrainParams;

/// Per-colour module biases and T_aN eligibilities of one robot.
#[derive(Debug, Clone, PartialEq)]
pub struct Adaptation {
    /// `B_k = g_A · V_thresh,k`, the bias current of module k's vision neurons.
    pub bias: Vec<f64>,
    /// Eligibility trace of T_aN_k ("V_TN"), charged by spikes of TLC_k / TRC_k.
    pub eligibility: Vec<f64>,
    g_a: f64,
    delta_vd: f64,
    delta_vh: f64,
    bias_min: f64,
    bias_max: f64,
    charge: f64,
    threshold: f64,
    decay: f64,
    /// Scratch for the per-module sum of one signal's contributions (no allocation per signal).
    delta: Vec<f64>,
}

impl Adaptation {
    pub fn new(p: &BrainParams, colours: usize) -> Self {
        Adaptation {
            bias: vec![p.bias_init; colours],
            eligibility: vec![0.0; colours],
            g_a: p.g_a,
            delta_vd: p.delta_vd,
            delta_vh: p.delta_vh,
            bias_min: p.bias_min,
            bias_max: p.bias_max,
            charge: p.tan_charge,
            threshold: p.tan_threshold,
            decay: p.tan_decay,
            delta: vec![0.0; colours],
        }
    }

    /// A spike of module k's target sensor TLC_k or TRC_k.
    #[inline]
    pub fn on_target_spike(&mut self, k: usize) {
        self.eligibility[k] += self.charge;
    }

    /// Whether T_aN_k is charged (`V_TN > V_TNthresh`).
    pub fn charged(&self, k: usize) -> bool {
        self.eligibility[k] > self.threshold
    }

    /// Apply one signal `r` in [−1, 1]: each charged module k contributes `r·ΔV_D` to `B_k` and
    /// `r·ΔV_H` to every other module's bias; contributions add up (summed over charged modules
    /// in colour order), are scaled by `g_A`, then each bias is clamped to its bounds; finally
    /// every eligibility is cleared. A signal with nothing charged changes no bias (but still
    /// clears, which is a no-op then). Returns whether any bias changed.
    pub fn apply_signal(&mut self, r: f64) -> bool {
        self.delta.iter_mut().for_each(|d| *d = 0.0);
        let mut any = false;
        for j in 0..self.bias.len() {
            if !self.charged(j) {
                continue;
            }
            any = true;
            for (k, d) in self.delta.iter_mut().enumerate() {
                *d += if k == j {
                    r * self.delta_vd
                } else {
                    r * self.delta_vh
                };
            }
        }
        let mut changed = false;
        if any {
            for (b, d) in self.bias.iter_mut().zip(&self.delta) {
                let nb = (*b + self.g_a * d).clamp(self.bias_min, self.bias_max);
                changed |= nb.to_bits() != b.to_bits();
                *b = nb;
            }
        }
        self.eligibility.iter_mut().for_each(|e| *e = 0.0);
        changed
    }

    /// End of a robot step: the optional decay of the traces (1 = latch).
    pub fn end_step(&mut self) {
        if self.decay != 1.0 {
            self.eligibility.iter_mut().for_each(|e| *e *= self.decay);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn four() -> Adaptation {
        Adaptation::new(&BrainParams::default(), 4)
    }

    fn visit(a: &mut Adaptation, k: usize) {
        a.on_target_spike(k);
    }

    #[test]
    fn one_colour_visited() {
        let mut a = four();
        visit(&mut a, 1);
        assert!(a.apply_signal(1.0));
        assert_eq!(a.bias, vec![20.0 - 0.6, 20.0 + 1.8, 20.0 - 0.6, 20.0 - 0.6]);
        assert_eq!(a.bias[1], 21.8);
        assert_eq!(a.bias[0], 19.4);
        assert_eq!(a.eligibility, vec![0.0; 4]);
    }

    #[test]
    fn two_colours_visited_add_up() {
        let mut a = four();
        visit(&mut a, 0);
        visit(&mut a, 2);
        visit(&mut a, 2); // several spikes charge it no more than one for the signal.
        a.apply_signal(1.0);
        // Visited: +1.8 − 0.6 = +1.2; others: −0.6 − 0.6 = −1.2.
        let up = 20.0 + (1.8 + -0.6);
        let down = 20.0 + (-0.6 + -0.6);
        assert_eq!(a.bias, vec![up, down, up, down]);
        assert!((up - 21.2).abs() < 1e-12 && (down - 18.8).abs() < 1e-12);
    }

    #[test]
    fn nothing_visited_no_change() {
        let mut a = four();
        assert!(!a.apply_signal(1.0));
        assert_eq!(a.bias, vec![20.0; 4]);
        // And no signal at all: charging alone changes no bias.
        visit(&mut a, 3);
        assert_eq!(a.bias, vec![20.0; 4]);
        assert!(a.charged(3));
    }

    #[test]
    fn punishment_and_half_reward() {
        let mut a = four();
        visit(&mut a, 0);
        a.apply_signal(-1.0);
        assert_eq!(a.bias, vec![20.0 - 1.8, 20.0 + 0.6, 20.0 + 0.6, 20.0 + 0.6]);
        assert_eq!(a.bias[0], 18.2);

        let mut a = four();
        visit(&mut a, 3);
        a.apply_signal(0.5);
        assert_eq!(
            a.bias,
            vec![
                20.0 + 0.5 * -0.6,
                20.0 + 0.5 * -0.6,
                20.0 + 0.5 * -0.6,
                20.0 + 0.5 * 1.8
            ]
        );
        assert_eq!(a.bias[3], 20.9);
        assert_eq!(a.bias[0], 19.7);
    }

    #[test]
    fn saturates_at_22_and_at_0() {
        let mut a = four();
        for _ in 0..3 {
            visit(&mut a, 0);
            a.apply_signal(1.0);
        }
        // 20 → 21.8 → 22 (clamped) → 22.
        assert_eq!(a.bias[0], 22.0);
        let mut a = four();
        a.bias = vec![0.3, 20.0, 20.0, 20.0];
        visit(&mut a, 1);
        a.apply_signal(1.0);
        assert_eq!(a.bias[0], 0.0);
        assert_eq!(a.bias[1], 21.8);
    }

    #[test]
    fn reaching_i_ina_inactivates() {
        let p = BrainParams::default();
        let mut a = four();
        // Colour 0 visited every cycle: the others lose 0.6 per reward.
        let mut b = 20.0;
        for n in 1..=10 {
            visit(&mut a, 0);
            a.apply_signal(1.0);
            b = f64::max(b + -0.6, 0.0);
            assert_eq!(a.bias[1], b, "after reward {n}");
        }
        // 20 − 10 × 0.6 in floating point: 13.999999999999993, at or below I_ina = 14 after the
        // tenth reward, and not after the ninth (14.6).
        assert_eq!(a.bias[1], 13.999999999999993);
        assert!(a.bias[1] <= p.i_ina);
        assert!(a.bias[1] + 0.6 > p.i_ina);
        assert_eq!(a.bias[0], 22.0);
    }

    #[test]
    fn decay_is_optional() {
        let mut a = Adaptation::new(
            &BrainParams {
                tan_decay: 0.5,
                ..BrainParams::default()
            },
            2,
        );
        visit(&mut a, 0);
        a.end_step();
        assert_eq!(a.eligibility[0], 0.5);
        assert!(!a.charged(0)); // 0.5 is not above the threshold 0.5.
        let mut latch = Adaptation::new(&BrainParams::default(), 2);
        visit(&mut latch, 0);
        for _ in 0..100 {
            latch.end_step();
        }
        assert!(latch.charged(0));
    }
}
