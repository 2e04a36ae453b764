//! The vectorised window kernel: [`LANES`] neurons per chunk stepped side by side through the
//! exact operations of the one-neuron-at-a-time integration, compiled for baseline x86-64 and
//! for AVX2 (picked at run time), with event-driven synapse delivery and STDP. Its invariant is
//! the network's: bit for bit the scalar integration, whichever way it runs (see `network`).

use super::exact::{Decay, SIGN, TINY, add_exact, mul_exact};
use super::simd::{Portable, Simd};
use super::{CHECK_EVERY, Chunk, Kernel, LANES, Lanes, Network};
use crate::neuron::Izhikevich;

/// The constants of one window, splatted.
#[derive(Clone, Copy)]
pub(super) struct Consts<F> {
    k004: F,
    k5: F,
    k140: F,
    dt: F,
    dt_a: F,
    b: F,
    floor: F,
    peak: F,
    tiny: F,
    zero: F,
    syn: DecayConsts<F>,
    inh: DecayConsts<F>,
    plus: DecayConsts<F>,
    minus: DecayConsts<F>,
}

#[derive(Clone, Copy)]
pub(super) struct DecayConsts<F> {
    pub(super) d: Decay,
    pub(super) factor: F,
    pub(super) exact_below: F,
    pub(super) fixed_below: F,
}

impl<F: Copy> Consts<F> {
    fn new<S: Simd<F = F>>(s: S, nrn: &Izhikevich, net: &Network) -> Self {
        let decay = |d: Decay| DecayConsts {
            d,
            factor: s.splat(d.factor),
            exact_below: s.splat(d.exact_below),
            fixed_below: s.splat(d.fixed_below),
        };
        Consts {
            k004: s.splat(0.04),
            k5: s.splat(5.0),
            k140: s.splat(140.0),
            dt: s.splat(nrn.dt),
            // `u + dt · a · (b v − u)` multiplies `dt · a` first.
            dt_a: s.splat(nrn.dt * nrn.a),
            b: s.splat(nrn.b),
            floor: s.splat(nrn.v_floor),
            peak: s.splat(nrn.v_peak),
            tiny: s.splat(TINY),
            zero: s.splat(0.0),
            syn: decay(net.decay_syn),
            inh: decay(net.decay_inh),
            plus: decay(net.stdp.decay_plus),
            minus: decay(net.stdp.decay_minus),
        }
    }
}

/// `Izhikevich::euler` on a chunk: the same operations in the same order.
#[inline(always)]
pub(super) fn euler<S: Simd>(s: S, k: &Consts<S::F>, v: S::F, u: S::F, i: S::F) -> (S::F, S::F) {
    // v + dt · (((0.04 v) v + 5 v) + 140 − u + i)
    let q = s.add(s.mul(s.mul(k.k004, v), v), s.mul(k.k5, v));
    let q = s.add(s.sub(s.add(q, k.k140), u), i);
    let nv = s.max_gt(s.add(v, s.mul(k.dt, q)), k.floor);
    // u + (dt · a) · (b v' − u)
    let nu = s.add(u, s.mul(k.dt_a, s.sub(s.mul(k.b, nv), u)));
    (nv, nu)
}

/// Decay one state variable of a chunk (see [`Decay`]): small lanes are multiplied as zeros
/// and left as they were, then finished by [`Decay::fix`] if any of them is no fixed point.
///
/// The result is put together as `(masked · factor) | (small lanes of x)` on the bits rather
/// than with a select: a select on the same mask would let the optimiser see that the product
/// of a small lane is never used and multiply the unmasked value instead, which is the
/// subnormal multiplication this avoids (it did so on the portable kernel). `+0 · factor` is
/// `+0`, whose bits are all zero, so the or takes the other side in each lane.
#[inline(always)]
pub(super) fn decay<S: Simd>(s: S, d: &DecayConsts<S::F>, x: &mut Lanes) {
    let xv = s.load(x);
    let a = s.abs(xv);
    let small = s.lt(a, d.exact_below);
    let p = s.mul(s.zero_where(small, xv), d.factor);
    s.store(x, s.or_bits(p, s.keep_where(small, xv)));
    if s.any(s.and(small, s.ge(a, d.fixed_below))) {
        d.d.fix(x, s.bits(small));
    }
}

impl Network {
    /// Integrate one window with the currents in `ext` held constant.
    pub fn run_window(&mut self) {
        let start = &mut self.start;
        start.ran = true;
        start.chunks.copy_from_slice(&self.chunks);
        start.syn_w.copy_from_slice(&self.syn_w);
        start.learn.copy_from_slice(&self.learn);
        start.stdp_enabled = self.stdp.enabled;
        self.run::<false>();
    }

    /// The membrane potential of every neuron over the last window, one row of `n` per trace
    /// sample (`v_peak` for a sample interval in which the neuron spiked, so spikes show in a
    /// 1 ms trace); zeros before the first window.
    ///
    /// Stepping does not record it (that would write 34 kB per robot step for a 4-colour brain
    /// that nobody reads): the window is run again from its saved start, which gives the same
    /// bits, and sampled on the way.
    pub(crate) fn trace(&self) -> Vec<f32> {
        let samples = self.steps_per_window / self.steps_per_sample;
        if !self.start.ran {
            return vec![0.0; self.n * samples];
        }
        let mut again = self.clone();
        again.chunks.copy_from_slice(&self.start.chunks);
        again.syn_w.copy_from_slice(&self.start.syn_w);
        again.learn.copy_from_slice(&self.start.learn);
        again.stdp.enabled = self.start.stdp_enabled;
        again.trace = vec![0.0; self.n * samples];
        again.run::<true>();
        again.trace
    }

    /// The window on the chosen kernel; `RECORD`: sample the membrane trace into `trace`.
    fn run<const RECORD: bool>(&mut self) {
        match self.kernel {
            #[cfg(target_arch = "x86_64")]
            Kernel::Avx2 => match pulp::x86::V3::try_new() {
                Some(simd) => simd.vectorize(Avx2Window::<RECORD>(self, simd)),
                None => self.window_portable::<RECORD>(),
            },
            _ => self.window_portable::<RECORD>(),
        }
    }

    #[inline(never)]
    fn window_portable<const RECORD: bool>(&mut self) {
        self.window::<_, RECORD>(Portable);
    }

    /// The whole window; inlined into each kernel, so each is compiled for its target.
    #[inline(always)]
    fn window<S: Simd, const RECORD: bool>(&mut self, s: S) {
        self.spikes_step.iter_mut().for_each(|c| *c = 0);
        self.spike_log.clear();
        let k = Consts::new(s, &self.neuron, self);
        let (ds, di, dp, dm) = (
            self.decay_syn,
            self.decay_inh,
            self.stdp.decay_plus,
            self.stdp.decay_minus,
        );
        // With τ₊ = τ₋ both traces start equal and receive the same spikes, so they stay
        // equal: decay one and copy it at the end.
        let merged = dp == dm
            && self
                .chunks
                .iter()
                .all(|c| (0..LANES).all(|l| c.x_pre[l].to_bits() == c.x_post[l].to_bits()));
        for c in &mut self.chunks {
            c.spiked = [0.0; LANES];
            c.constant = !c.has_input && ds.all_fixed(&c.syn) && di.all_fixed(&c.syn_inh);
            c.frozen = false;
            // A bias below `TINY` (zero included) could meet a subnormal input; so could an
            // external current of −0, which the window's `ext + syn` does not special-case.
            c.tiny_ext = (0..LANES).any(|l| {
                let (e, b) = (c.ext[l], c.bias[l]);
                (e != 0.0 && e.abs() < TINY) || e.to_bits() == SIGN || b.abs() < TINY
            });
            if c.constant {
                for l in 0..LANES {
                    c.input[l] = add_exact(add_exact(c.ext[l], c.syn[l]), c.syn_inh[l]);
                    c.drive[l] = add_exact(c.bias[l], c.input[l]);
                }
            }
            c.traces_live = !(dp.all_fixed(&c.x_pre) && (merged || dm.all_fixed(&c.x_post)));
            c.idle = false;
            c.held = 0;
        }
        self.active.clear();
        self.active.extend(0..self.chunks.len() as u32);
        let sps = self.steps_per_sample;
        let (mut to_check, mut to_sample, mut row) = (CHECK_EVERY, sps, 0);
        for step in 0..self.steps_per_window {
            to_check -= 1;
            if to_check == 0 {
                to_check = CHECK_EVERY;
                self.step_chunks::<S, true>(s, &k, merged);
                let chunks = &self.chunks;
                self.active.retain(|&c| !chunks[c as usize].idle);
            } else {
                self.step_chunks::<S, false>(s, &k, merged);
            }
            if !self.fired.is_empty() {
                self.deliver(step as u32, merged);
                self.fired.clear();
            }
            if RECORD {
                to_sample -= 1;
                if to_sample == 0 {
                    to_sample = sps;
                    self.sample(s, &k, row);
                    row += 1;
                }
            }
        }
        if merged {
            for c in &mut self.chunks {
                c.x_post = c.x_pre;
            }
        }
    }

    /// One Euler step of every chunk. Spiking neurons are reset and listed in `fired` in index
    /// order. `CHECK`: also look for chunks that froze and traces that settled.
    #[inline(always)]
    fn step_chunks<S: Simd, const CHECK: bool>(&mut self, s: S, k: &Consts<S::F>, merged: bool) {
        let nrn = &self.neuron;
        for &ci in &self.active {
            let ci = ci as usize;
            let c = &mut self.chunks[ci];
            let spiked = if c.constant {
                if c.frozen {
                    false
                } else {
                    let (v, u) = (s.load(&c.v), s.load(&c.u));
                    let (nv, nu) = euler(s, k, v, u, s.load(&c.drive));
                    s.store(&mut c.v, nv);
                    s.store(&mut c.u, nu);
                    let spiked = s.any(s.ge(nv, k.peak));
                    if CHECK && !spiked && s.all(s.and(s.same_bits(nv, v), s.same_bits(nu, u))) {
                        c.frozen = true;
                    }
                    spiked
                }
            } else {
                let (ext, syn, inh) = (s.load(&c.ext), s.load(&c.syn), s.load(&c.syn_inh));
                // `ext + syn`: where `ext` is +0 (an interneuron's), that is `syn` itself (+0 for
                // a zero `syn`), formed on the bits: the hardware would spend microcode on a
                // `syn` that has decayed into the subnormal range. Elsewhere `ext` is at least
                // `TINY` (`tiny_ext` sends the rest to `exact_inputs`) and the sum is normal.
                // The two sides are put together with an or, not a select (see `decay`).
                let ext0 = s.same_bits(ext, k.zero);
                let syn_alone = s.zero_where(s.eq(syn, k.zero), syn);
                let hw = s.add(ext, s.zero_where(ext0, syn));
                let s1 = s.or_bits(s.keep_where(ext0, syn_alone), hw);
                // `s1 + syn_inh` can only come out subnormal where both are below `TINY` and
                // not both zero.
                let small = |x| s.lt(s.abs(x), k.tiny);
                let risky = s.and(
                    s.and(small(s1), small(inh)),
                    s.or(s.ne(s1, k.zero), s.ne(inh, k.zero)),
                );
                let (inp, drive) = if c.tiny_ext || s.any(risky) {
                    exact_inputs(c, k.syn.d, k.inh.d);
                    (s.load(&c.input), s.load(&c.drive))
                } else {
                    c.held = 0;
                    let inp = s.add(s1, inh);
                    (inp, s.add(s.load(&c.bias), inp))
                };
                s.store(&mut c.input, inp);
                let (nv, nu) = euler(s, k, s.load(&c.v), s.load(&c.u), drive);
                s.store(&mut c.v, nv);
                s.store(&mut c.u, nu);
                decay(s, &k.syn, &mut c.syn);
                decay(s, &k.inh, &mut c.syn_inh);
                s.any(s.ge(nv, k.peak))
            };
            if c.traces_live {
                decay(s, &k.plus, &mut c.x_pre);
                if !merged {
                    decay(s, &k.minus, &mut c.x_post);
                }
                if CHECK
                    && k.plus.d.all_fixed(&c.x_pre)
                    && (merged || k.minus.d.all_fixed(&c.x_post))
                {
                    c.traces_live = false;
                }
            }
            if CHECK {
                c.idle = c.frozen && !c.traces_live;
            }
            if spiked {
                reset_spiking(nrn, c, ci, self.n, &mut self.fired);
            }
        }
    }

    /// Row `row` of the membrane trace: `v`, or `v_peak` where the neuron spiked since the last
    /// sample.
    #[inline(always)]
    fn sample<S: Simd>(&mut self, s: S, k: &Consts<S::F>, row: usize) {
        let n = self.n;
        let out = &mut self.trace[row * n..(row + 1) * n];
        for (o, c) in out.chunks_mut(LANES).zip(&mut self.chunks) {
            let marked = s.ne(s.load(&c.spiked), k.zero);
            let v = s.to_f32(s.select(marked, k.peak, s.load(&c.v)));
            match <&mut [f32; LANES]>::try_from(&mut *o) {
                Ok(o) => *o = v,
                Err(_) => o.copy_from_slice(&v[..o.len()]),
            }
            c.spiked = [0.0; LANES];
        }
    }

    /// Handle the spikes of step `s`: synaptic delivery, STDP, then the traces. Weights are
    /// read for delivery before STDP changes them; pairs of spikes in the same step are not
    /// counted (traces are incremented after both updates). Sums and products go through
    /// `add_exact`/`mul_exact`, which give the hardware's bits without its subnormal cost.
    fn deliver(&mut self, s: u32, merged: bool) {
        let st = &self.stdp;
        let chunks = &mut self.chunks;
        let at = |i: usize| (i / LANES, i % LANES);
        let x_post = |chunks: &[Chunk], q: usize| {
            let (c, l) = at(q);
            if merged {
                chunks[c].x_pre[l]
            } else {
                chunks[c].x_post[l]
            }
        };
        for &p in &self.fired {
            let p = p as usize;
            self.spikes_step[p] += 1;
            self.spikes_total[p] += 1;
            self.spike_log.push((p as u32, s));
            for e in self.out_start[p] as usize..self.out_start[p + 1] as usize {
                let (c, l) = at(self.syn_post[e] as usize);
                let w = self.syn_w[e];
                chunks[c].held &= !(1 << l);
                if w >= 0.0 {
                    chunks[c].syn[l] = add_exact(chunks[c].syn[l], w);
                } else {
                    chunks[c].syn_inh[l] = add_exact(chunks[c].syn_inh[l], w);
                }
                if st.enabled && self.syn_plastic[e] && self.learn[p] {
                    // Pre after post: depression by the postsynaptic trace.
                    let xq = x_post(chunks, self.syn_post[e] as usize);
                    let dw = mul_exact(xq, st.a_minus);
                    self.syn_w[e] = f64::max(add_exact(self.syn_w[e], -dw), 0.0);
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
                    let (c, l) = at(pre);
                    let dw = mul_exact(chunks[c].x_pre[l], st.a_plus);
                    self.syn_w[e] = f64::min(add_exact(self.syn_w[e], dw), st.w_max);
                }
            }
        }
        for &p in &self.fired {
            let (c, l) = at(p as usize);
            let c = &mut chunks[c];
            c.x_pre[l] += 1.0;
            if !merged {
                c.x_post[l] += 1.0;
            }
            c.traces_live = true;
            c.idle = false;
        }
    }
}

/// The window compiled for AVX2: `pulp` runs `call` under `#[target_feature]` once the CPU is
/// known to have it, and everything the window does is inlined into it.
#[cfg(target_arch = "x86_64")]
pub(super) struct Avx2Window<'a, const RECORD: bool>(&'a mut Network, pulp::x86::V3);

#[cfg(target_arch = "x86_64")]
impl<const RECORD: bool> pulp::NullaryFnOnce for Avx2Window<'_, RECORD> {
    type Output = ();

    #[inline(always)]
    fn call(self) {
        self.0.window::<_, RECORD>(self.1);
    }
}

/// Reset the neurons of chunk `ci` that reached `v_peak`, mark them for the trace and list them
/// in `fired`.
#[cold]
#[inline(never)]
pub(super) fn reset_spiking(
    nrn: &Izhikevich,
    c: &mut Chunk,
    ci: usize,
    n: usize,
    fired: &mut Vec<u32>,
) {
    for l in 0..LANES {
        let i = ci * LANES + l;
        if i < n && c.v[l] >= nrn.v_peak {
            c.v[l] = nrn.c;
            c.u[l] += nrn.d;
            c.spiked[l] = 1.0;
            fired.push(i as u32);
        }
    }
}

/// Whether `(ext + syn) + inh` could be subnormal on the way: a sum of two terms below `TINY`,
/// not both zero. (If `ext` or `syn` is at least `TINY`, so is `ext + syn` but for a
/// cancellation the currents of a brain do not come near, and a sum with a term at least that
/// large is normal.)
#[inline(always)]
pub(super) fn risky(ext: f64, syn: f64, inh: f64) -> bool {
    let small = |x: f64| x.abs() < TINY;
    small(ext) && small(syn) && (ext != 0.0 || syn != 0.0 || (inh != 0.0 && small(inh)))
}

/// `ext + syn + syn_inh` and `bias + input` of a chunk that holds values so small that the
/// hardware's sums could be subnormal: `add_exact` in the lanes that have them, the hardware in
/// the others. A lane whose currents are both fixed points of their decays keeps its sums
/// until a spike reaches it (`Chunk::held`): they cannot change, and a quiet interneuron's
/// currents sit there for as long as nothing reaches it.
#[cold]
#[inline(never)]
pub(super) fn exact_inputs(c: &mut Chunk, syn: Decay, inh: Decay) {
    for l in 0..LANES {
        if c.held & (1 << l) != 0 {
            continue;
        }
        let (e, sy, ih, b) = (c.ext[l], c.syn[l], c.syn_inh[l], c.bias[l]);
        if c.tiny_ext || risky(e, sy, ih) {
            c.input[l] = add_exact(add_exact(e, sy), ih);
            c.drive[l] = add_exact(b, c.input[l]);
        } else {
            c.input[l] = e + sy + ih;
            c.drive[l] = b + c.input[l];
        }
        if sy.abs() < syn.fixed_below && ih.abs() < inh.fixed_below {
            c.held |= 1 << l;
        }
    }
}

#[cfg(test)]
pub(super) mod kernel_tests {
    use super::super::CsInit;
    use super::*;
    use swarmstep_proto::BrainParams;
    use swarmstep_proto::brain::CsWeights;

    /// Every state variable of a network, as bits.
    fn bits(n: &Network) -> Vec<u64> {
        let mut out = Vec::new();
        for col in n.state_columns() {
            out.extend(col.iter().map(f64::to_bits));
        }
        out.extend(n.syn_w.iter().map(|x| x.to_bits()));
        out.extend(n.spikes_step.iter().map(|&c| u64::from(c)));
        out.extend(n.spikes_total.iter().copied());
        out.extend(
            n.spike_log
                .iter()
                .map(|&(i, s)| u64::from(i) << 32 | u64::from(s)),
        );
        out.extend(n.trace().iter().map(|x| u64::from(x.to_bits())));
        out
    }

    /// Window `w` of a script with bursts of input and long quiet stretches (currents and
    /// traces decay into the subnormal range and stick there).
    pub(in crate::network) fn drive(net: &mut Network, w: u64) {
        let quiet = (40..140).contains(&w) || w % 50 > 44;
        let n = net.len();
        for i in 0..n {
            let k = (w * 7 + i as u64 * 13) % 17;
            net.set_ext(i, if quiet || k > 9 { 0.0 } else { k as f64 * 1.3 });
        }
        // The motor neurons' noise: never quiet.
        net.set_ext(n - 2, ((w % 11) as f64 - 5.0) * 0.3);
        net.set_ext(n - 1, ((w % 7) as f64 - 3.0) * 0.4);
        for (i, l) in net.learn.iter_mut().enumerate() {
            *l = (w + i as u64).is_multiple_of(3);
        }
    }

    pub(in crate::network) fn cases() -> Vec<(BrainParams, usize)> {
        let d = BrainParams::default;
        // STDP on in the first two: the experiment's default freezes it, these cases test
        // that the kernels agree on the learning path too.
        vec![
            (
                BrainParams {
                    stdp_enabled: true,
                    ..d()
                },
                4,
            ),
            (
                BrainParams {
                    stdp_enabled: true,
                    stdp_tau_plus_ms: 15.0,
                    stdp_tau_minus_ms: 25.0,
                    cs_weights: CsWeights::Naive,
                    ..d()
                },
                3,
            ),
            (
                BrainParams {
                    dt_ms: 0.5,
                    window_ms: 100.0,
                    trace_dt_ms: 2.0,
                    w_contact_inh: -900.0,
                    ..d()
                },
                6,
            ),
        ]
    }

    pub(in crate::network) const CS: CsInit = CsInit {
        to_visln: [12.0, 8.0, 2.0],
        to_visrn: [2.0, 8.0, 12.0],
    };

    #[test]
    fn portable_and_avx2_kernels_give_the_same_bits() {
        for (p, colours) in cases() {
            let mut portable = Network::new(&p, colours, CS);
            let mut best = portable.clone();
            assert_eq!(portable.set_kernel(Kernel::Portable), Kernel::Portable);
            let kernel = best.set_kernel(Kernel::Avx2);
            println!("comparing the portable kernel with {}", kernel.name());
            let mut subnormal = false;
            for w in 0..300 {
                drive(&mut portable, w);
                drive(&mut best, w);
                portable.run_window();
                best.run_window();
                assert!(
                    bits(&portable) == bits(&best),
                    "window {w}: the kernels differ"
                );
                let cols = [portable.syn(), portable.syn_inh(), portable.x_pre()];
                subnormal |= cols.iter().any(|c| c.iter().any(f64::is_subnormal));
            }
            // The script did reach the regimes it is meant to cover.
            assert!(portable.spikes_total.iter().sum::<u64>() > 1000);
            assert!(subnormal, "no current or trace reached the subnormal range");
        }
    }
}
