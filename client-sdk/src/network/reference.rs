//! The plain integration the vectorised window must reproduce bit for bit: one neuron at a
//! time through `Izhikevich::step`, decays as hardware multiplications, the trace recorded
//! while stepping — the network's window as it was before it was vectorised (test only).

use super::{Kernel, Network};
use crate::neuron::Izhikevich;

/// A copy of a [`Network`]'s state and synapses, stepped the plain way.
pub(super) struct Reference {
    nrn: Izhikevich,
    steps: usize,
    sps: usize,
    f_syn: f64,
    f_inh: f64,
    f_plus: f64,
    f_minus: f64,
    a_plus: f64,
    a_minus: f64,
    w_max: f64,
    pub(super) stdp: bool,
    pub(super) v: Vec<f64>,
    pub(super) u: Vec<f64>,
    pub(super) bias: Vec<f64>,
    pub(super) ext: Vec<f64>,
    pub(super) syn: Vec<f64>,
    pub(super) syn_inh: Vec<f64>,
    pub(super) input: Vec<f64>,
    pub(super) x_pre: Vec<f64>,
    pub(super) x_post: Vec<f64>,
    pub(super) spikes_step: Vec<u32>,
    pub(super) spikes_total: Vec<u64>,
    last_spike: Vec<u32>,
    out_start: Vec<u32>,
    syn_pre: Vec<u32>,
    syn_post: Vec<u32>,
    pub(super) syn_w: Vec<f64>,
    syn_plastic: Vec<bool>,
    pub(super) learn: Vec<bool>,
    pin_start: Vec<u32>,
    pin_syn: Vec<u32>,
    pub(super) spike_log: Vec<(u32, u32)>,
    pub(super) trace: Vec<f32>,
    fired: Vec<u32>,
}

impl Reference {
    pub(super) fn of(net: &Network) -> Reference {
        let col = |c: super::Column<'_>| c.iter().collect::<Vec<f64>>();
        let n = net.len();
        Reference {
            nrn: net.neuron,
            steps: net.steps_per_window,
            sps: net.steps_per_sample,
            f_syn: net.decay_syn.factor,
            f_inh: net.decay_inh.factor,
            f_plus: net.stdp.decay_plus.factor,
            f_minus: net.stdp.decay_minus.factor,
            a_plus: net.stdp.a_plus,
            a_minus: net.stdp.a_minus,
            w_max: net.stdp.w_max,
            stdp: net.stdp.enabled,
            v: col(net.v()),
            u: col(net.u()),
            bias: col(net.bias()),
            ext: col(net.ext()),
            syn: col(net.syn()),
            syn_inh: col(net.syn_inh()),
            input: col(net.input()),
            x_pre: col(net.x_pre()),
            x_post: col(net.x_post()),
            spikes_step: net.spikes_step.clone(),
            spikes_total: net.spikes_total.clone(),
            last_spike: vec![0; n],
            out_start: net.out_start.clone(),
            syn_pre: net.syn_pre.clone(),
            syn_post: net.syn_post.clone(),
            syn_w: net.syn_w.clone(),
            syn_plastic: net.syn_plastic.clone(),
            learn: net.learn.clone(),
            pin_start: net.pin_start.clone(),
            pin_syn: net.pin_syn.clone(),
            spike_log: Vec::new(),
            trace: vec![0.0; n * (net.steps_per_window / net.steps_per_sample)],
            fired: Vec::new(),
        }
    }

    pub(super) fn run_window(&mut self) {
        let n = self.v.len();
        self.spikes_step.iter_mut().for_each(|c| *c = 0);
        self.last_spike.iter_mut().for_each(|c| *c = 0);
        self.spike_log.clear();
        for s in 0..self.steps {
            self.fired.clear();
            for i in 0..n {
                let inp = self.ext[i] + self.syn[i] + self.syn_inh[i];
                self.input[i] = inp;
                if self
                    .nrn
                    .step(&mut self.v[i], &mut self.u[i], self.bias[i] + inp)
                {
                    self.fired.push(i as u32);
                }
                self.syn[i] *= self.f_syn;
                self.syn_inh[i] *= self.f_inh;
                self.x_pre[i] *= self.f_plus;
                self.x_post[i] *= self.f_minus;
            }
            if !self.fired.is_empty() {
                self.deliver(s as u32);
            }
            if (s + 1).is_multiple_of(self.sps) {
                let row = (s + 1) / self.sps - 1;
                let since = (s + 1 - self.sps) as u32;
                for i in 0..n {
                    self.trace[row * n + i] = if self.last_spike[i] > since {
                        self.nrn.v_peak as f32
                    } else {
                        self.v[i] as f32
                    };
                }
            }
        }
    }

    fn deliver(&mut self, s: u32) {
        for k in 0..self.fired.len() {
            let p = self.fired[k] as usize;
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
                if self.stdp && self.syn_plastic[e] && self.learn[p] {
                    self.syn_w[e] = f64::max(self.syn_w[e] - self.a_minus * self.x_post[q], 0.0);
                }
            }
            if self.stdp {
                for j in self.pin_start[p] as usize..self.pin_start[p + 1] as usize {
                    let e = self.pin_syn[j] as usize;
                    let pre = self.syn_pre[e] as usize;
                    if self.learn[pre] {
                        self.syn_w[e] =
                            f64::min(self.syn_w[e] + self.a_plus * self.x_pre[pre], self.w_max);
                    }
                }
            }
        }
        for &p in &self.fired {
            self.x_pre[p as usize] += 1.0;
            self.x_post[p as usize] += 1.0;
        }
    }
}

#[test]
fn the_window_is_the_plain_integration_bit_for_bit() {
    use super::kernel::kernel_tests::{CS, cases, drive};
    for (p, colours) in cases() {
        for kernel in [Kernel::Portable, Kernel::Avx2] {
            let mut net = Network::new(&p, colours, CS);
            net.set_kernel(kernel);
            let mut plain = Reference::of(&net);
            // The first quiet stretch (windows 40..140) takes currents and traces subnormal.
            for w in 0..160 {
                drive(&mut net, w);
                plain.ext = net.ext().iter().collect();
                plain.learn.clone_from(&net.learn);
                net.run_window();
                plain.run_window();
                let bits =
                    |xs: &mut dyn Iterator<Item = f64>| xs.map(f64::to_bits).collect::<Vec<_>>();
                let same = |a: super::Column<'_>, b: &[f64]| {
                    bits(&mut a.iter()) == bits(&mut b.iter().copied())
                };
                assert!(
                    same(net.v(), &plain.v)
                        && same(net.u(), &plain.u)
                        && same(net.bias(), &plain.bias)
                        && same(net.syn(), &plain.syn)
                        && same(net.syn_inh(), &plain.syn_inh)
                        && same(net.input(), &plain.input)
                        && same(net.x_pre(), &plain.x_pre)
                        && same(net.x_post(), &plain.x_post)
                        && bits(&mut net.syn_w.iter().copied())
                            == bits(&mut plain.syn_w.iter().copied())
                        && net.spikes_step == plain.spikes_step
                        && net.spikes_total == plain.spikes_total
                        && net.spike_log == plain.spike_log,
                    "{} kernel, window {w}: the state differs from the plain integration",
                    kernel.name()
                );
                let trace: Vec<u32> = net.trace().iter().map(|x| x.to_bits()).collect();
                let want: Vec<u32> = plain.trace.iter().map(|x| x.to_bits()).collect();
                assert!(
                    trace == want,
                    "{} kernel, window {w}: the trace differs",
                    kernel.name()
                );
            }
        }
    }
}
