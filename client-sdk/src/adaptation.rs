//! Threshold adaptation (MODEL.md §4): the module biases `B_k`, the eligibility traces of the
//! threshold-adaptation neurons T_aN_k, and how a reward or punishment signal changes them
//! under each `AdaptationRule`.

use swarmstep_proto::BrainParams;
use swarmstep_proto::brain::{AdaptationRule, Inactivation};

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
    rule: AdaptationRule,
    /// `Some(i_ina)` when an inactivated module's target sensors no longer charge its T_aN.
    charge_above: Option<f64>,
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
            rule: p.adaptation_rule,
            charge_above: (p.inactivation == Inactivation::Module).then_some(p.i_ina),
            delta: vec![0.0; colours],
        }
    }

    /// A spike of module k's target sensor TLC_k or TRC_k. With `inactivation: module` an
    /// inactivated module (`B_k ≤ i_ina`) is not charged.
    #[inline]
    pub fn on_target_spike(&mut self, k: usize) {
        if self.charge_above.is_none_or(|i_ina| self.bias[k] > i_ina) {
            self.eligibility[k] += self.charge;
        }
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
    ///
    /// Under `balanced` the others get `−r·ΔV_D/(n − 1)` each instead of `r·ΔV_H`, and under
    /// `none` nothing changes (the traces are still cleared).
    pub fn apply_signal(&mut self, r: f64) -> bool {
        self.delta.iter_mut().for_each(|d| *d = 0.0);
        let n = self.bias.len();
        let other = match self.rule {
            // `team` reaches a brain resolved (ScenarioConfig::brain_params); SpikingBrain::new
            // refuses it unresolved.
            AdaptationRule::Paper | AdaptationRule::Team => self.delta_vh,
            AdaptationRule::Balanced if n > 1 => -self.delta_vd / (n - 1) as f64,
            AdaptationRule::Balanced => 0.0,
            AdaptationRule::None => {
                self.eligibility.iter_mut().for_each(|e| *e = 0.0);
                return false;
            }
        };
        let mut any = false;
        for j in 0..n {
            if !self.charged(j) {
                continue;
            }
            any = true;
            for (k, d) in self.delta.iter_mut().enumerate() {
                *d += if k == j { r * self.delta_vd } else { r * other };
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

    fn with(rule: AdaptationRule, inactivation: Inactivation, colours: usize) -> Adaptation {
        Adaptation::new(
            &BrainParams {
                adaptation_rule: rule,
                inactivation,
                ..BrainParams::default()
            },
            colours,
        )
    }

    #[test]
    fn balanced_rule_keeps_the_total_for_any_number_of_colours() {
        for n in [2, 3, 4, 6, 9] {
            let mut a = with(AdaptationRule::Balanced, Inactivation::Module, n);
            // One robot reaching every colour: neutral.
            (0..n).for_each(|k| visit(&mut a, k));
            a.apply_signal(1.0);
            for &b in &a.bias {
                assert!((b - 20.0).abs() < 1e-12, "{n} colours: {:?}", a.bias);
            }
            // One colour: +1.8 on it, the same 1.8 taken from the others in total.
            visit(&mut a, 0);
            a.apply_signal(1.0);
            let total: f64 = a.bias.iter().sum();
            assert!((total - 20.0 * n as f64).abs() < 1e-9, "{n}: {:?}", a.bias);
            assert_eq!(a.bias[0], 21.8);
            assert!((a.bias[1] - (20.0 - 1.8 / (n - 1) as f64)).abs() < 1e-12);
        }
        // The paper's rule is neutral for four colours only: +1.8 − 3·0.6 = 0, but for six
        // colours a robot reaching all of them loses 1.8 − 5·0.6 = −1.2 on each.
        let mut p = with(AdaptationRule::Paper, Inactivation::Module, 6);
        (0..6).for_each(|k| visit(&mut p, k));
        p.apply_signal(1.0);
        assert!((p.bias[0] - 18.8).abs() < 1e-12, "{:?}", p.bias);
        // For four colours the two rules agree.
        let (mut a, mut b) = (
            with(AdaptationRule::Balanced, Inactivation::Module, 4),
            four(),
        );
        visit(&mut a, 2);
        visit(&mut b, 2);
        a.apply_signal(1.0);
        b.apply_signal(1.0);
        for (x, y) in a.bias.iter().zip(&b.bias) {
            assert!((x - y).abs() < 1e-12);
        }
    }

    #[test]
    fn no_adaptation_is_the_control() {
        let mut a = with(AdaptationRule::None, Inactivation::Module, 4);
        visit(&mut a, 1);
        assert!(!a.apply_signal(1.0));
        assert!(!a.apply_signal(-1.0));
        assert_eq!(a.bias, vec![20.0; 4]);
        assert_eq!(a.eligibility, vec![0.0; 4]);
    }

    #[test]
    fn an_inactivated_module_is_not_charged_unless_only_vision_is_off() {
        for (inactivation, charged) in [(Inactivation::Module, false), (Inactivation::Vision, true)]
        {
            let mut a = with(AdaptationRule::Paper, inactivation, 4);
            a.bias[2] = 14.0;
            visit(&mut a, 2);
            assert_eq!(a.charged(2), charged, "{inactivation:?}");
            a.bias[2] = 14.000001;
            visit(&mut a, 2);
            assert!(a.charged(2), "above I_ina it is charged");
        }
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
