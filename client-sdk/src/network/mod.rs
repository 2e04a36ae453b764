//! The network of one robot (MODEL.md §3): neuron layout, synapse lists, and the integration of
//! one robot step's window with current-based synapses and trace-based STDP.
//!
//! State is structure-of-arrays (`v`, `u`, `bias`, `ext`, `syn`, traces …), one entry per
//! Izhikevich neuron, stored in chunks of [`LANES`] neurons so that one Euler step of a chunk is
//! a handful of vector instructions. Synapses are stored sparsely, grouped by presynaptic neuron
//! (CSR), and delivered only when their neuron spikes. No dense matrix and no nalgebra: the
//! weight matrix of a 4-colour robot is 28 × 28 with about 80 non-zeros, spikes are rare (a few
//! per neuron per 300 ms window), so an event-driven sparse delivery costs a handful of additions
//! per spike where a dense mat-vec would cost 784 multiplications per 0.25 ms step.
//!
//! Every synapse has the same time constant, so one synaptic current per *postsynaptic* neuron
//! suffices: it decays by `exp(−dt/τ_syn)` per step and a presynaptic spike adds `w` to it. A
//! spike at step s reaches its targets at step s + 1 (one-step transmission delay).
//!
//! The T_aN neurons are not integrated here: they are eligibility traces (see `adaptation`).
//!
//! # Bit for bit, whichever way it runs
//! Every neuron goes through exactly the floating-point operations of the one-neuron-at-a-time
//! integration (`Izhikevich::step`, then the four decays), in the same order; a chunk does them
//! for [`LANES`] neurons side by side, which changes nothing in any lane. The window is compiled
//! twice, for baseline x86-64 and for AVX2 (picked at run time, [`Kernel`]); no fused
//! multiply-add is used on either (Rust never contracts `a * b + c`). What the integration skips
//! it skips only where the skipped operation provably returns its input bit for bit:
//! - a chunk of sensor neurons (no incoming synapse, so a constant input over the window) whose
//!   `v` and `u` came out of a step unchanged is at a fixed point and is not stepped again in
//!   that window ("frozen");
//! - a chunk whose traces all sit where the decay no longer changes them (`Decay`) is not
//!   decayed until one of its neurons spikes.
//!
//! # No subnormal arithmetic
//! A trace or current that is not refreshed decays into the subnormal range and then sticks a
//! few dozen units of the last place above zero. x86 runs every multiplication with a subnormal
//! operand or result, and every addition with a subnormal result, in microcode — about a
//! hundred times slower than the vector instruction around it. The window never hands such an
//! operation to the hardware: the decay of a value that small is done in integer arithmetic
//! (`Decay::mul_exact`, the correctly rounded product), and so is a sum of two such values
//! (`add_exact`). Both are tested against the hardware's results.
//!
//! # The membrane trace
//! Stepping does not record it; `Network::trace` runs the last window again from its saved
//! start and samples it on the way (see there).

mod exact;
mod kernel;
#[cfg(test)]
mod reference;
mod simd;

use crate::neuron::Izhikevich;
use exact::Decay;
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

/// Neurons per chunk of the state: one AVX2 vector of `f64`.
pub const LANES: usize = 4;

/// One state variable of a chunk.
type Lanes = [f64; LANES];

/// `v`, `u` and every other per-neuron variable of [`LANES`] neurons, side by side, with what
/// the window knows about the chunk.
#[derive(Debug, Clone, Copy, PartialEq)]
struct Chunk {
    v: Lanes,
    u: Lanes,
    bias: Lanes,
    /// Sensor (or noise) current, held constant over a window.
    ext: Lanes,
    /// Synaptic current.
    syn: Lanes,
    /// Inhibitory synaptic current (negative weights), decaying more slowly than `syn`.
    syn_inh: Lanes,
    /// `ext + syn + syn_inh` at the last Euler step (for snapshots).
    input: Lanes,
    /// Presynaptic trace (decays with τ₊; read when the neuron's targets spike: LTP).
    x_pre: Lanes,
    /// Postsynaptic trace (decays with τ₋; read when the neuron's sources spike: LTD).
    x_post: Lanes,
    /// `bias + input`, when the input is constant over the window.
    drive: Lanes,
    /// 1 for a lane that spiked since the last trace sample, else 0.
    spiked: Lanes,
    /// Some lane is the target of a synapse.
    has_input: bool,
    /// No lane has input, and the synaptic currents are at rest: `drive` is constant.
    constant: bool,
    /// Constant, and `v`, `u` came out of a step unchanged: nothing changes any more.
    frozen: bool,
    /// Some trace is still decaying.
    traces_live: bool,
    /// Frozen with settled traces: nothing to do until a neuron of it spikes (it cannot: its
    /// state is a fixed point) or the window ends.
    idle: bool,
    /// The window's external current (not +0) or bias (also 0) is below 2⁻¹⁰²¹ in some lane,
    /// so the input sums are always formed in `exact_inputs`.
    tiny_ext: bool,
    /// Lanes (a bit each) whose `input` and `drive` still hold for their currents, which are
    /// fixed points of the decays (see `exact_inputs`); cleared when a spike reaches the lane.
    held: u8,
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

/// Which compiled version of the window integration runs. Both give the same bits; AVX2 is
/// picked at run time where the CPU has it ([`Kernel::best`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Kernel {
    /// Plain arrays, compiled for the baseline of the target (SSE2 on x86-64).
    Portable,
    /// x86-64 with AVX2 (x86-64-v3).
    Avx2,
}

impl Kernel {
    /// The fastest kernel this CPU runs.
    pub fn best() -> Kernel {
        #[cfg(target_arch = "x86_64")]
        if pulp::x86::V3::try_new().is_some() {
            return Kernel::Avx2;
        }
        Kernel::Portable
    }

    pub fn name(self) -> &'static str {
        match self {
            Kernel::Portable => "portable",
            Kernel::Avx2 => "avx2",
        }
    }
}

/// How often (in Euler steps) the window looks for frozen chunks and settled traces.
const CHECK_EVERY: usize = 16;

#[derive(Debug, Clone, PartialEq)]
pub struct Network {
    neuron: Izhikevich,
    stdp: Stdp,
    decay_syn: Decay,
    /// Per-step decay of the inhibitory synaptic current (`tau_syn_inh_ms`).
    decay_inh: Decay,
    steps_per_window: usize,
    steps_per_sample: usize,
    kernel: Kernel,
    /// Izhikevich neurons, in the internal order; `chunks` holds them [`LANES`] at a time, the
    /// last chunk padded with inert lanes (bias 0, at rest, no synapses, never read).
    n: usize,
    chunks: Vec<Chunk>,
    pub(crate) spikes_step: Vec<u32>,
    pub(crate) spikes_total: Vec<u64>,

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
    /// What the last window started from, to run it again for [`Network::trace`].
    start: WindowStart,
    /// Where a run again writes the membrane trace (empty while stepping: see
    /// [`Network::trace`]).
    trace: Vec<f32>,
    /// Neurons that spiked in the current Euler step, in index order.
    fired: Vec<u32>,
    /// Chunks with something to do in the current Euler step (see `Chunk::idle`).
    active: Vec<u32>,
}

/// Everything a window depends on besides the parameters, as it was when the window started.
#[derive(Debug, Clone, PartialEq)]
struct WindowStart {
    ran: bool,
    chunks: Vec<Chunk>,
    syn_w: Vec<f64>,
    learn: Vec<bool>,
    stdp_enabled: bool,
}

/// A per-neuron state variable of a [`Network`], read lane by lane.
#[derive(Debug, Clone, Copy)]
pub(crate) struct Column<'a> {
    chunks: &'a [Chunk],
    n: usize,
    field: fn(&Chunk) -> &Lanes,
}

impl Column<'_> {
    pub(crate) fn len(&self) -> usize {
        self.n
    }

    pub(crate) fn get(&self, i: usize) -> f64 {
        (self.field)(&self.chunks[i / LANES])[i % LANES]
    }

    pub(crate) fn iter(&self) -> impl Iterator<Item = f64> + '_ {
        (0..self.n).map(|i| self.get(i))
    }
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
        // Padding lanes: bias 0, no input, at their resting point.
        let mut chunks: Vec<Chunk> = bias
            .chunks(LANES)
            .map(|b| {
                let mut c = Chunk {
                    v: [0.0; LANES],
                    u: [0.0; LANES],
                    bias: [0.0; LANES],
                    ext: [0.0; LANES],
                    syn: [0.0; LANES],
                    syn_inh: [0.0; LANES],
                    input: [0.0; LANES],
                    x_pre: [0.0; LANES],
                    x_post: [0.0; LANES],
                    drive: [0.0; LANES],
                    spiked: [0.0; LANES],
                    has_input: false,
                    constant: false,
                    frozen: false,
                    traces_live: false,
                    idle: false,
                    tiny_ext: false,
                    held: 0,
                };
                c.bias[..b.len()].copy_from_slice(b);
                for l in 0..LANES {
                    (c.v[l], c.u[l]) = neuron.resting_state(c.bias[l]);
                }
                c
            })
            .collect();
        for e in &edges {
            chunks[e.1 / LANES].has_input = true;
        }
        let steps_per_window = p.steps_per_window();
        let steps_per_sample = p.steps_per_trace_sample();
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
            kernel: Kernel::best(),
            n,
            spikes_step: vec![0; n],
            spikes_total: vec![0; n],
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
            start: WindowStart {
                ran: false,
                chunks: chunks.clone(),
                syn_w: edges.iter().map(|e| e.2).collect(),
                learn: vec![true; n],
                stdp_enabled: p.stdp_enabled,
            },
            trace: Vec::new(),
            fired: Vec::with_capacity(n),
            active: Vec::with_capacity(chunks.len()),
            chunks,
        }
    }

    pub fn len(&self) -> usize {
        self.n
    }

    pub fn is_empty(&self) -> bool {
        self.n == 0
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

    /// The kernel [`Network::run_window`] uses.
    pub fn kernel(&self) -> Kernel {
        self.kernel
    }

    /// Use `kernel` from now on if this CPU runs it, else the portable one; returns the kernel
    /// in use. Every kernel gives the same bits.
    pub fn set_kernel(&mut self, kernel: Kernel) -> Kernel {
        self.kernel = match kernel {
            Kernel::Avx2 if Kernel::best() == Kernel::Avx2 => Kernel::Avx2,
            _ => Kernel::Portable,
        };
        self.kernel
    }

    fn column(&self, field: fn(&Chunk) -> &Lanes) -> Column<'_> {
        Column {
            chunks: &self.chunks,
            n: self.n,
            field,
        }
    }

    pub(crate) fn v(&self) -> Column<'_> {
        self.column(|c| &c.v)
    }
    pub(crate) fn u(&self) -> Column<'_> {
        self.column(|c| &c.u)
    }
    pub(crate) fn bias(&self) -> Column<'_> {
        self.column(|c| &c.bias)
    }
    pub(crate) fn ext(&self) -> Column<'_> {
        self.column(|c| &c.ext)
    }
    pub(crate) fn syn(&self) -> Column<'_> {
        self.column(|c| &c.syn)
    }
    pub(crate) fn syn_inh(&self) -> Column<'_> {
        self.column(|c| &c.syn_inh)
    }
    pub(crate) fn input(&self) -> Column<'_> {
        self.column(|c| &c.input)
    }
    pub(crate) fn x_pre(&self) -> Column<'_> {
        self.column(|c| &c.x_pre)
    }
    pub(crate) fn x_post(&self) -> Column<'_> {
        self.column(|c| &c.x_post)
    }

    /// Every per-neuron state variable, in the order the state hash feeds them: `v`, `u`, bias,
    /// external current, excitatory and inhibitory synaptic current, input, and the pre- and
    /// postsynaptic traces.
    pub(crate) fn state_columns(&self) -> [Column<'_>; 9] {
        [
            self.v(),
            self.u(),
            self.bias(),
            self.ext(),
            self.syn(),
            self.syn_inh(),
            self.input(),
            self.x_pre(),
            self.x_post(),
        ]
    }

    /// Set the external current of neuron `i` (held over the next window).
    pub(crate) fn set_ext(&mut self, i: usize, x: f64) {
        assert!(i < self.n, "neuron {i} of {}", self.n);
        self.chunks[i / LANES].ext[i % LANES] = x;
    }

    /// Set the bias current of neuron `i`.
    pub(crate) fn set_bias(&mut self, i: usize, x: f64) {
        assert!(i < self.n, "neuron {i} of {}", self.n);
        self.chunks[i / LANES].bias[i % LANES] = x;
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
}
