//! The network of one robot (MODEL.md §3): neuron layout, synapse lists, and the integration of
//! one robot step's window with current-based synapses and trace-based STDP.
//!
//! State is structure-of-arrays (`v`, `u`, `bias`, `ext`, `syn`, traces …), one entry per
//! Izhikevich neuron, so the inner loop is a straight pass over a few `f64` slices. Synapses are
//! stored sparsely, grouped by presynaptic neuron (CSR), and delivered only when their neuron
//! spikes. No dense matrix and no nalgebra: the weight matrix of a 4-colour robot is 28 × 28
//! with about 80 non-zeros, spikes are rare (a few per neuron per 300 ms window), so an
//! event-driven sparse delivery costs a handful of additions per spike where a dense mat-vec
//! would cost 784 multiplications per 0.25 ms step; and plain loops keep the order of floating
//! point operations fixed, which the bit-exactness of runs depends on.
//!
//! Every synapse has the same time constant, so one synaptic current per *postsynaptic* neuron
//! suffices: it decays by `exp(−dt/τ_syn)` per step and a presynaptic spike adds `w` to it. A
//! spike at step s reaches its targets at step s + 1 (one-step transmission delay).
//!
//! The T_aN neurons are not integrated here: they are eligibility traces (see `adaptation`).

use crate::neuron::Izhikevich;
use swarmstep_proto::BrainParams;

/// Number of neurons before the first colour module: CL, CR, DL, DR.
const AVOID: usize = 4;
/// Izhikevich neurons per colour module: TLC, TRC, V0, V1, V2 (T_aN lives in `adaptation`).
const PER_MODULE: usize = 5;

pub const CL: usize = 0;
pub const CR: usize = 1;
pub const DL: usize = 2;
pub const DR: usize = 3;

/// Index of a module neuron: `role` 0 = TLC, 1 = TRC, 2..=4 = V0..V2.
#[inline]
pub const fn module_neuron(k: usize, role: usize) -> usize {
    AVOID + PER_MODULE * k + role
}
pub const TLC: usize = 0;
pub const TRC: usize = 1;
/// Role of vision neuron V_j: `V0 + j`.
pub const V0: usize = 2;

/// Indices of the four output-side neurons for `colours` modules.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Outputs {
    pub visln: usize,
    pub visrn: usize,
    pub mln: usize,
    pub mrn: usize,
}

impl Outputs {
    pub const fn new(colours: usize) -> Self {
        let base = AVOID + PER_MODULE * colours;
        Outputs {
            visln: base,
            visrn: base + 1,
            mln: base + 2,
            mrn: base + 3,
        }
    }
}

/// Izhikevich neurons of a robot with `colours` modules.
pub const fn neuron_count(colours: usize) -> usize {
    AVOID + PER_MODULE * colours + 4
}

/// Initial CS weights `[V0, V1, V2]` onto VISLN and onto VISRN, the same for every module.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CsInit {
    pub to_visln: [f64; 3],
    pub to_visrn: [f64; 3],
}

/// Pair-based additive STDP on traces; factors precomputed per Euler step.
#[derive(Debug, Clone, PartialEq)]
struct Stdp {
    enabled: bool,
    a_plus: f64,
    a_minus: f64,
    w_max: f64,
    decay_plus: Decay,
    decay_minus: Decay,
}

/// A per-Euler-step exponential decay `x ← x · factor` that skips the multiplication where it
/// cannot change `x`: bit for bit the same result, without the subnormal arithmetic.
///
/// A trace or current that is not refreshed decays into the subnormal range and then sticks
/// there: once `|x|` is a few dozen units of the last place, `x · factor` rounds back to `x`.
/// x86 handles each subnormal multiplication in microcode (~100 cycles), so a quiet neuron's
/// traces cost more than all of its other arithmetic together (80 % of the brain's time in
/// closed loop, by `perf annotate`). `fixed_below` is the smallest positive magnitude whose
/// product does change; every magnitude below it (zero included) is checked at construction to
/// be a fixed point, and round-to-nearest is symmetric, so negative values behave the same.
#[derive(Debug, Clone, Copy, PartialEq)]
struct Decay {
    factor: f64,
    fixed_below: f64,
}

impl Decay {
    fn new(factor: f64) -> Decay {
        // Subnormals are `k · 2⁻¹⁰⁷⁴` for bit patterns k = 1 …; the fixed ones come first.
        let mut k = 1u64;
        while k < 1 << 20 && f64::from_bits(k) * factor == f64::from_bits(k) {
            k += 1;
        }
        Decay {
            factor,
            fixed_below: f64::from_bits(k),
        }
    }

    #[inline(always)]
    fn apply(self, x: &mut f64) {
        // A NaN is multiplied, as it was before (`abs() < …` is false for it).
        if x.abs() >= self.fixed_below || x.is_nan() {
            *x *= self.factor;
        }
    }
}

#[derive(Debug, Clone, PartialEq)]
pub struct Network {
    neuron: Izhikevich,
    stdp: Stdp,
    decay_syn: Decay,
    /// Per-step decay of the inhibitory synaptic current (`tau_syn_inh_ms`).
    decay_inh: Decay,
    steps_per_window: usize,
    steps_per_sample: usize,

    // Neuron state, internal order.
    pub(crate) v: Vec<f64>,
    pub(crate) u: Vec<f64>,
    pub(crate) bias: Vec<f64>,
    /// Sensor (or noise) current, held constant over a window.
    pub(crate) ext: Vec<f64>,
    /// Synaptic current.
    pub(crate) syn: Vec<f64>,
    /// Inhibitory synaptic current (negative weights), decaying more slowly than `syn`.
    pub(crate) syn_inh: Vec<f64>,
    /// `ext + syn` at the last Euler step (for snapshots).
    pub(crate) input: Vec<f64>,
    /// Presynaptic trace (decays with τ₊; read when the neuron's targets spike: LTP).
    pub(crate) x_pre: Vec<f64>,
    /// Postsynaptic trace (decays with τ₋; read when the neuron's sources spike: LTD).
    pub(crate) x_post: Vec<f64>,
    pub(crate) spikes_step: Vec<u32>,
    pub(crate) spikes_total: Vec<u64>,
    /// Step index + 1 of the neuron's last spike in the current window (0: none).
    last_spike: Vec<u32>,

    // Synapses, grouped by presynaptic neuron: those of neuron p are `out_start[p]..out_start[p+1]`.
    out_start: Vec<u32>,
    pub(crate) syn_pre: Vec<u32>,
    pub(crate) syn_post: Vec<u32>,
    pub(crate) syn_w: Vec<f64>,
    pub(crate) syn_plastic: Vec<bool>,
    /// Per presynaptic neuron: whether its plastic synapses learn in this window (the STDP
    /// gate, set by the brain before each window).
    pub(crate) learn: Vec<bool>,
    /// Plastic synapses grouped by postsynaptic neuron: `pin_syn[pin_start[q]..pin_start[q+1]]`.
    pin_start: Vec<u32>,
    pin_syn: Vec<u32>,

    // Recordings of the last window, preallocated.
    /// `(neuron, step)` of every spike in the last window, in time order.
    pub(crate) spike_log: Vec<(u32, u32)>,
    /// Membrane potential of every neuron, one row of `n` per sample (`v_peak` for a sample
    /// interval in which the neuron spiked, so spikes show in a 1 ms trace).
    pub(crate) trace: Vec<f32>,
    fired: Vec<u32>,
}

impl Network {
    /// The network of MODEL.md §3 for `colours` modules, each neuron at its resting point.
    /// `params` must have passed `BrainParams::validate`.
    pub fn new(p: &BrainParams, colours: usize, cs: CsInit) -> Self {
        let n = neuron_count(colours);
        let o = Outputs::new(colours);
        let mut bias = vec![p.sensor_bias; n];
        for k in 0..colours {
            for j in 0..3 {
                bias[module_neuron(k, V0 + j)] = p.bias_init;
            }
        }
        bias[o.visln] = p.interneuron_bias;
        bias[o.visrn] = p.interneuron_bias;
        bias[o.mln] = p.motor_tonic;
        bias[o.mrn] = p.motor_tonic;

        // (pre, post, weight, plastic) in a fixed order: that order is the snapshot's.
        let mut edges: Vec<(usize, usize, f64, bool)> = Vec::new();
        // Obstacle avoidance: a left contact/obstacle turns the robot right (left wheel
        // forward, right wheel back), and any of them silences target approach. The right
        // side's cross inhibition is weaker (`avoid_asymmetry`) so a head-on contact pivots
        // the robot right rather than trapping it.
        for (pre, own, other, w_exc, w_inh) in [
            (CL, o.mln, o.mrn, p.w_contact_exc, p.w_contact_inh),
            (
                CR,
                o.mrn,
                o.mln,
                p.w_contact_exc,
                p.w_contact_inh * (1.0 - p.avoid_asymmetry),
            ),
            (DL, o.mln, o.mrn, p.w_distance_exc, p.w_distance_inh),
            (
                DR,
                o.mrn,
                o.mln,
                p.w_distance_exc,
                p.w_distance_inh * (1.0 - p.avoid_asymmetry),
            ),
        ] {
            edges.push((pre, own, w_exc, false));
            edges.push((pre, other, w_inh, false));
            edges.push((pre, o.visln, p.w_avoid_vis, false));
            edges.push((pre, o.visrn, p.w_avoid_vis, false));
        }
        for k in 0..colours {
            // Innate US paths: the target under the left front turns the robot left (speeds up
            // the right wheel), and vice versa.
            edges.push((module_neuron(k, TLC), o.visrn, p.w_target_vis, false));
            edges.push((module_neuron(k, TRC), o.visln, p.w_target_vis, false));
            // Plastic CS paths: every vision neuron onto both interneurons; STDP learns which
            // matter (V0 → VISRN, V2 → VISLN, V1 → both).
            for j in 0..3 {
                let pre = module_neuron(k, V0 + j);
                edges.push((pre, o.visln, cs.to_visln[j], true));
                edges.push((pre, o.visrn, cs.to_visrn[j], true));
            }
        }
        edges.push((o.visln, o.mln, p.w_vis_motor, false));
        edges.push((o.visrn, o.mrn, p.w_vis_motor, false));
        // Stable sort by pre keeps the listed order within a neuron's outgoing synapses.
        edges.sort_by_key(|e| e.0);

        let mut out_start = vec![0u32; n + 1];
        for e in &edges {
            out_start[e.0 + 1] += 1;
        }
        for i in 0..n {
            out_start[i + 1] += out_start[i];
        }
        let mut pin_start = vec![0u32; n + 1];
        for e in edges.iter().filter(|e| e.3) {
            pin_start[e.1 + 1] += 1;
        }
        for i in 0..n {
            pin_start[i + 1] += pin_start[i];
        }
        let mut pin_syn = vec![0u32; pin_start[n] as usize];
        let mut fill = pin_start.clone();
        for (s, e) in edges.iter().enumerate().filter(|(_, e)| e.3) {
            pin_syn[fill[e.1] as usize] = s as u32;
            fill[e.1] += 1;
        }

        let neuron = Izhikevich::from_params(p);
        let (v, u): (Vec<f64>, Vec<f64>) = bias.iter().map(|&b| neuron.resting_state(b)).unzip();
        let steps_per_window = p.steps_per_window();
        let steps_per_sample = p.steps_per_trace_sample();
        let samples = steps_per_window / steps_per_sample;
        Network {
            neuron,
            stdp: Stdp {
                enabled: p.stdp_enabled,
                a_plus: p.stdp_a_plus,
                a_minus: p.stdp_a_minus,
                w_max: p.cs_w_max,
                decay_plus: Decay::new(libm::exp(-p.dt_ms / p.stdp_tau_plus_ms)),
                decay_minus: Decay::new(libm::exp(-p.dt_ms / p.stdp_tau_minus_ms)),
            },
            decay_syn: Decay::new(libm::exp(-p.dt_ms / p.tau_syn_ms)),
            decay_inh: Decay::new(libm::exp(-p.dt_ms / p.tau_syn_inh_ms)),
            steps_per_window,
            steps_per_sample,
            v,
            u,
            bias,
            ext: vec![0.0; n],
            syn: vec![0.0; n],
            syn_inh: vec![0.0; n],
            input: vec![0.0; n],
            x_pre: vec![0.0; n],
            x_post: vec![0.0; n],
            spikes_step: vec![0; n],
            spikes_total: vec![0; n],
            last_spike: vec![0; n],
            out_start,
            syn_pre: edges.iter().map(|e| e.0 as u32).collect(),
            syn_post: edges.iter().map(|e| e.1 as u32).collect(),
            syn_w: edges.iter().map(|e| e.2).collect(),
            syn_plastic: edges.iter().map(|e| e.3).collect(),
            learn: vec![true; n],
            pin_start,
            pin_syn,
            // Generous: a neuron spikes at most every few steps; beyond this the log grows
            // once and keeps its capacity.
            spike_log: Vec::with_capacity(n * 64),
            trace: vec![0.0; n * samples],
            fired: Vec::with_capacity(n),
        }
    }

    pub fn len(&self) -> usize {
        self.v.len()
    }

    pub fn is_empty(&self) -> bool {
        self.v.is_empty()
    }

    pub fn steps_per_window(&self) -> usize {
        self.steps_per_window
    }

    pub fn steps_per_sample(&self) -> usize {
        self.steps_per_sample
    }

    pub fn dt(&self) -> f64 {
        self.neuron.dt
    }

    pub fn set_stdp(&mut self, enabled: bool) {
        self.stdp.enabled = enabled;
    }

    /// Weight of the synapse `pre → post`, if there is one.
    pub fn weight(&self, pre: usize, post: usize) -> Option<f64> {
        let (a, b) = (
            self.out_start[pre] as usize,
            self.out_start[pre + 1] as usize,
        );
        (a..b)
            .find(|&s| self.syn_post[s] as usize == post)
            .map(|s| self.syn_w[s])
    }

    /// Integrate one window with the currents in `ext` held constant.
    pub fn run_window(&mut self) {
        let n = self.v.len();
        self.spikes_step.iter_mut().for_each(|c| *c = 0);
        self.last_spike.iter_mut().for_each(|c| *c = 0);
        self.spike_log.clear();
        let nrn = self.neuron;
        let (ds, dp, dm) = (self.decay_syn, self.stdp.decay_plus, self.stdp.decay_minus);
        let di = self.decay_inh;
        let sps = self.steps_per_sample;
        for s in 0..self.steps_per_window {
            self.fired.clear();
            {
                let v = &mut self.v[..n];
                let u = &mut self.u[..n];
                let bias = &self.bias[..n];
                let ext = &self.ext[..n];
                let syn = &mut self.syn[..n];
                let syn_inh = &mut self.syn_inh[..n];
                let input = &mut self.input[..n];
                let x_pre = &mut self.x_pre[..n];
                let x_post = &mut self.x_post[..n];
                for i in 0..n {
                    let inp = ext[i] + syn[i] + syn_inh[i];
                    input[i] = inp;
                    if nrn.step(&mut v[i], &mut u[i], bias[i] + inp) {
                        self.fired.push(i as u32);
                    }
                    ds.apply(&mut syn[i]);
                    di.apply(&mut syn_inh[i]);
                    dp.apply(&mut x_pre[i]);
                    dm.apply(&mut x_post[i]);
                }
            }
            if !self.fired.is_empty() {
                self.deliver(s as u32);
            }
            if (s + 1).is_multiple_of(sps) {
                let row = (s + 1) / sps - 1;
                let since = (s + 1 - sps) as u32;
                let out = &mut self.trace[row * n..(row + 1) * n];
                for ((o, &last), &v) in out.iter_mut().zip(&self.last_spike).zip(&self.v) {
                    *o = if last > since {
                        nrn.v_peak as f32
                    } else {
                        v as f32
                    };
                }
            }
        }
    }

    /// Handle the spikes of step `s`: synaptic delivery, STDP, then the traces. Weights are
    /// read for delivery before STDP changes them; pairs of spikes in the same step are not
    /// counted (traces are incremented after both updates).
    fn deliver(&mut self, s: u32) {
        let st = &self.stdp;
        for &p in &self.fired {
            let p = p as usize;
            self.spikes_step[p] += 1;
            self.spikes_total[p] += 1;
            self.last_spike[p] = s + 1;
            self.spike_log.push((p as u32, s));
            for e in self.out_start[p] as usize..self.out_start[p + 1] as usize {
                let q = self.syn_post[e] as usize;
                let w = self.syn_w[e];
                if w >= 0.0 {
                    self.syn[q] += w;
                } else {
                    self.syn_inh[q] += w;
                }
                if st.enabled && self.syn_plastic[e] && self.learn[p] {
                    // Pre after post: depression by the postsynaptic trace.
                    self.syn_w[e] = f64::max(self.syn_w[e] - st.a_minus * self.x_post[q], 0.0);
                }
            }
            if st.enabled {
                for &e in &self.pin_syn[self.pin_start[p] as usize..self.pin_start[p + 1] as usize]
                {
                    let e = e as usize;
                    let pre = self.syn_pre[e] as usize;
                    if !self.learn[pre] {
                        continue;
                    }
                    // Post after pre: potentiation by the presynaptic trace.
                    self.syn_w[e] = f64::min(self.syn_w[e] + st.a_plus * self.x_pre[pre], st.w_max);
                }
            }
        }
        for &p in &self.fired {
            self.x_pre[p as usize] += 1.0;
            self.x_post[p as usize] += 1.0;
        }
    }
}

#[cfg(test)]
mod decay_tests {
    use super::Decay;

    #[test]
    fn skipping_fixed_points_gives_the_bits_of_the_multiplication() {
        for tau in [1.0, 5.0, 10.0, 20.0, 40.0, 200.0, 1e6] {
            let d = Decay::new(libm::exp(-0.25 / tau));
            let mut samples: Vec<f64> = (0..5000u64).map(f64::from_bits).collect();
            samples.extend([1.0, 1e-300, f64::MIN_POSITIVE, 3.5, f64::NAN, f64::INFINITY]);
            for x in samples.clone() {
                for x in [x, -x] {
                    let mut fast = x;
                    d.apply(&mut fast);
                    assert_eq!(
                        fast.to_bits(),
                        (x * d.factor).to_bits(),
                        "tau {tau}, x {x:e}"
                    );
                }
            }
            // A value decayed for long enough sticks above zero, as plain multiplication does.
            let (mut a, mut b) = (1.0f64, 1.0f64);
            for _ in 0..200_000 {
                d.apply(&mut a);
                b *= d.factor;
                assert_eq!(a.to_bits(), b.to_bits());
            }
        }
    }
}
