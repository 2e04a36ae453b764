//! `SpikingBrain`: the paper's reference brain (MODEL.md §2–4) behind the `Brain` trait —
//! sensor encoding, the network window, transduction to wheel speeds, signals, snapshots and
//! the state hash.
//!
//! # Frames that do not fit
//! A frame whose protocol version, robot, colour list (names *and* order) or tick does not fit
//! this brain, or whose values are out of range, is **rejected**: the brain's state is left
//! untouched, `step` answers with a stopped robot (both wheels 0) and `bias: None`, the error is
//! kept in [`SpikingBrain::last_error`] and counted in [`SpikingBrain::rejected_frames`]
//! (which is part of the state hash, so a run that had rejections never hashes equal to one
//! that had none). Callers that can handle an error use [`SpikingBrain::try_step`] instead.
//!
//! *Why one file* (past 700 lines): one type's robot step (check, encode, window, transduce, hash)
//! read top to bottom; its last quarter is the golden tests that pin its digests, kept beside the
//! code they pin.

use crate::Brain;
use crate::adaptation::Adaptation;
use crate::hash::StateHasher;
use crate::network::{self, CL, CR, CsInit, DL, DR, Kernel, Network, Outputs, TLC, TRC, V0};
use crate::weights::PretrainedWeights;
use rand_chacha::ChaCha8Rng;
use rand_core::{RngCore, SeedableRng};
use sha2::{Digest, Sha256};
use swarmstep_proto::brain::{AdaptationRule, CsWeights, Exploration, StdpGate};
use swarmstep_proto::{
    BrainParams, BrainSnapshot, ConfigError, MotorCommand, NeuronSnapshot, PROTOCOL_VERSION,
    SensorFrame, SynapseSnapshot,
};

/// Why a brain could not be built or a frame was rejected.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum BrainError {
    #[error("invalid brain parameters: {0}")]
    Params(#[from] ConfigError),
    #[error("colour names must be unique and non-empty; {0:?} is not")]
    BadColour(String),
    #[error("the checked-in pre-trained weights could not be read: {0}")]
    PretrainedWeights(String),
    #[error("frame has protocol version {got}, this brain speaks {expected}")]
    ProtocolVersion { expected: u32, got: u32 },
    #[error("frame is for robot {got:?}, this brain is {expected:?}")]
    WrongRobot { expected: String, got: String },
    #[error(
        "frame colours {got:?} do not match the brain's modules {expected:?} (names and order)"
    )]
    ColourMismatch {
        expected: Vec<String>,
        got: Vec<String>,
    },
    #[error("frame tick {got} is not after the last processed tick {last}")]
    StaleTick { last: u64, got: u64 },
    #[error("frame field {field} = {value} is outside {range}")]
    OutOfRange {
        field: String,
        value: f32,
        range: &'static str,
    },
    #[error("pre-training did not reach its goal within {trials} trials (last probe: {probe})")]
    PretrainDidNotConverge { trials: u32, probe: String },
}

/// Role names of NeuronSnapshot, in the stable neuron order.
const ROLE_CONTACT: &str = "contact";
const ROLE_DISTANCE: &str = "distance";
const ROLE_TARGET: &str = "target";
const ROLE_VISION: &str = "vision";
const ROLE_ADAPTATION: &str = "adaptation";
const ROLE_INTERNEURON: &str = "interneuron";
const ROLE_MOTOR: &str = "motor";

/// One entry of the stable neuron order: either an Izhikevich neuron of the network or the
/// T_aN of a module.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Slot {
    Net(usize),
    TaN(usize),
}

#[derive(Debug, Clone)]
struct NeuronInfo {
    name: String,
    role: &'static str,
    module: Option<usize>,
    slot: Slot,
}

/// The reference spiking brain of one robot.
#[derive(Debug, Clone)]
pub struct SpikingBrain {
    params: BrainParams,
    robot: String,
    colours: Vec<String>,
    net: Network,
    adapt: Adaptation,
    out: Outputs,
    rng: ChaCha8Rng,
    /// Noise currents of MLN / MRN held over the last window.
    noise: [f64; 2],
    tick: Option<u64>,
    wheels: [f32; 2],
    /// `exploration: scan`: robot steps since the robot last had a target in view (or was
    /// avoiding), modulo one scan-and-wander round.
    scan_phase: u32,
    rejected: u64,
    last_error: Option<BrainError>,
    /// Stable neuron order of snapshots: CL, CR, DL, DR, per colour TLC, TRC, V0, V1, V2, TaN,
    /// then VISLN, VISRN, MLN, MRN.
    neurons: Vec<NeuronInfo>,
    /// Internal network index → name (for synapse snapshots).
    net_names: Vec<String>,
}

/// The RNG of a robot's exploration noise, keyed by the seed *and* the robot name so that
/// robots given the same (session) seed still wander differently.
fn noise_rng(seed: u64, robot: &str) -> ChaCha8Rng {
    let mut h = Sha256::new();
    h.update(b"swarmstep/brain-noise/v1");
    h.update(seed.to_le_bytes());
    h.update((robot.len() as u64).to_le_bytes());
    h.update(robot.as_bytes());
    ChaCha8Rng::from_seed(h.finalize().into())
}

/// Uniform in [−1, 1) from the top 53 bits of one RNG word: integer arithmetic and one exact
/// scaling, identical on every platform.
fn uniform_pm1(rng: &mut ChaCha8Rng) -> f64 {
    let x = (rng.next_u64() >> 11) as f64 * (1.0 / (1u64 << 53) as f64);
    2.0 * x - 1.0
}

impl SpikingBrain {
    /// A brain for `robot` with one module per colour in `colours` (the session's colour
    /// order), its exploration noise seeded from `seed` and the robot name.
    pub fn new(
        params: &BrainParams,
        colours: &[String],
        robot: &str,
        seed: u64,
    ) -> Result<Self, BrainError> {
        params.validate()?;
        if params.adaptation_rule == AdaptationRule::Team {
            return Err(BrainError::Params(ConfigError {
                field: "adaptation_rule".into(),
                message: "`team` depends on the team's size: build the brain from the scenario's ScenarioConfig::brain_params(), which resolves it".into(),
            }));
        }
        for (i, c) in colours.iter().enumerate() {
            if c.is_empty() || colours[..i].contains(c) {
                return Err(BrainError::BadColour(c.clone()));
            }
        }
        let cs = match &params.cs_weights {
            CsWeights::Pretrained => PretrainedWeights::checked_in()
                .map_err(BrainError::PretrainedWeights)?
                .cs_init(),
            CsWeights::Naive => CsInit {
                to_visln: [params.cs_w_naive; 3],
                to_visrn: [params.cs_w_naive; 3],
            },
            CsWeights::Explicit { to_visln, to_visrn } => CsInit {
                to_visln: *to_visln,
                to_visrn: *to_visrn,
            },
        };
        let k = colours.len();
        let net = Network::new(params, k, cs);
        let out = Outputs::new(k);

        let mut net_names = vec![String::new(); net.len()];
        let mut neurons = Vec::with_capacity(net.len() + k);
        let mut push = |name: String, role: &'static str, module: Option<usize>, slot: Slot| {
            if let Slot::Net(i) = slot {
                net_names[i] = name.clone();
            }
            neurons.push(NeuronInfo {
                name,
                role,
                module,
                slot,
            });
        };
        push("CL".into(), ROLE_CONTACT, None, Slot::Net(CL));
        push("CR".into(), ROLE_CONTACT, None, Slot::Net(CR));
        push("DL".into(), ROLE_DISTANCE, None, Slot::Net(DL));
        push("DR".into(), ROLE_DISTANCE, None, Slot::Net(DR));
        for (m, c) in colours.iter().enumerate() {
            push(
                format!("TLC_{c}"),
                ROLE_TARGET,
                Some(m),
                Slot::Net(network::module_neuron(m, TLC)),
            );
            push(
                format!("TRC_{c}"),
                ROLE_TARGET,
                Some(m),
                Slot::Net(network::module_neuron(m, TRC)),
            );
            for j in 0..3 {
                push(
                    format!("V{j}_{c}"),
                    ROLE_VISION,
                    Some(m),
                    Slot::Net(network::module_neuron(m, V0 + j)),
                );
            }
            push(format!("TaN_{c}"), ROLE_ADAPTATION, Some(m), Slot::TaN(m));
        }
        push("VISLN".into(), ROLE_INTERNEURON, None, Slot::Net(out.visln));
        push("VISRN".into(), ROLE_INTERNEURON, None, Slot::Net(out.visrn));
        push("MLN".into(), ROLE_MOTOR, None, Slot::Net(out.mln));
        push("MRN".into(), ROLE_MOTOR, None, Slot::Net(out.mrn));

        Ok(SpikingBrain {
            params: params.clone(),
            robot: robot.to_owned(),
            colours: colours.to_vec(),
            net,
            adapt: Adaptation::new(params, k),
            out,
            rng: noise_rng(seed, robot),
            noise: [0.0; 2],
            tick: None,
            wheels: [0.0; 2],
            scan_phase: 0,
            rejected: 0,
            last_error: None,
            neurons,
            net_names,
        })
    }

    pub fn params(&self) -> &BrainParams {
        &self.params
    }

    pub fn robot(&self) -> &str {
        &self.robot
    }

    pub fn colours(&self) -> &[String] {
        &self.colours
    }

    /// Module biases `B_k` in colour order.
    pub fn bias(&self) -> &[f64] {
        &self.adapt.bias
    }

    /// T_aN eligibility traces in colour order.
    pub fn eligibility(&self) -> &[f64] {
        &self.adapt.eligibility
    }

    /// Tick of the last processed frame.
    pub fn tick(&self) -> Option<u64> {
        self.tick
    }

    /// Frames rejected so far (see the module doc).
    pub fn rejected_frames(&self) -> u64 {
        self.rejected
    }

    /// Why the most recent rejected frame was rejected.
    pub fn last_error(&self) -> Option<&BrainError> {
        self.last_error.as_ref()
    }

    /// Stable neuron names in snapshot order.
    pub fn neuron_names(&self) -> impl Iterator<Item = &str> {
        self.neurons.iter().map(|n| n.name.as_str())
    }

    /// Izhikevich neuron updates per robot step (neurons × Euler steps): the bench's unit.
    pub fn neuron_updates_per_step(&self) -> u64 {
        (self.net.len() * self.net.steps_per_window()) as u64
    }

    /// Weight of the synapse between two named neurons, if it exists.
    pub fn weight(&self, pre: &str, post: &str) -> Option<f64> {
        let find = |name: &str| self.net_names.iter().position(|n| n == name);
        self.net.weight(find(pre)?, find(post)?)
    }

    /// Current CS weights of module `k`: `[V0, V1, V2]` onto VISLN and onto VISRN.
    pub fn cs_weights(&self, k: usize) -> Option<CsInit> {
        if k >= self.colours.len() {
            return None;
        }
        let mut cs = CsInit {
            to_visln: [0.0; 3],
            to_visrn: [0.0; 3],
        };
        for j in 0..3 {
            let pre = network::module_neuron(k, V0 + j);
            cs.to_visln[j] = self.net.weight(pre, self.out.visln)?;
            cs.to_visrn[j] = self.net.weight(pre, self.out.visrn)?;
        }
        Some(cs)
    }

    /// The compiled version of the network integration in use (AVX2 where the CPU has it).
    pub fn kernel(&self) -> Kernel {
        self.net.kernel()
    }

    /// Use another compiled version of the network integration (the portable one, say, to
    /// compare speeds): every result is the same bit for bit. Returns the kernel in use.
    pub fn set_kernel(&mut self, kernel: Kernel) -> Kernel {
        self.net.set_kernel(kernel)
    }

    /// Switch STDP on or off (pre-training probes; experiments that freeze the weights).
    pub fn set_stdp(&mut self, enabled: bool) {
        self.params.stdp_enabled = enabled;
        self.net.set_stdp(enabled);
    }

    fn check(&self, f: &SensorFrame) -> Result<(), BrainError> {
        if f.protocol_version != PROTOCOL_VERSION {
            return Err(BrainError::ProtocolVersion {
                expected: PROTOCOL_VERSION,
                got: f.protocol_version,
            });
        }
        if f.robot != self.robot {
            return Err(BrainError::WrongRobot {
                expected: self.robot.clone(),
                got: f.robot.clone(),
            });
        }
        if f.colours.len() != self.colours.len()
            || f.colours
                .iter()
                .zip(&self.colours)
                .any(|(s, c)| s.colour != *c)
        {
            return Err(BrainError::ColourMismatch {
                expected: self.colours.clone(),
                got: f.colours.iter().map(|s| s.colour.clone()).collect(),
            });
        }
        if let Some(last) = self.tick
            && f.tick <= last
        {
            return Err(BrainError::StaleTick { last, got: f.tick });
        }
        // The field's name is written only for a value out of range: a step allocates nothing
        // but its command.
        let unit = |field: &dyn Fn() -> String, x: f32| {
            if (0.0..=1.0).contains(&x) {
                Ok(())
            } else {
                Err(BrainError::OutOfRange {
                    field: field(),
                    value: x,
                    range: "[0, 1]",
                })
            }
        };
        for (i, &d) in f.distance.iter().enumerate() {
            unit(&|| format!("distance[{i}]"), d)?;
        }
        for (k, s) in f.colours.iter().enumerate() {
            for (j, &x) in s.vision.iter().enumerate() {
                unit(&|| format!("colours[{k}].vision[{j}]"), x)?;
            }
        }
        for (i, &r) in f.signals.iter().enumerate() {
            if !(-1.0..=1.0).contains(&r) {
                return Err(BrainError::OutOfRange {
                    field: format!("signals[{i}]"),
                    value: r,
                    range: "[-1, 1]",
                });
            }
        }
        Ok(())
    }

    /// Process one frame, or say why it does not fit (state untouched then).
    pub fn try_step(&mut self, f: &SensorFrame) -> Result<MotorCommand, BrainError> {
        self.check(f)?;
        let p = &self.params;
        let o = self.out;
        let on = |b: bool, i: f64| if b { i } else { 0.0 };
        let net = &mut self.net;
        net.set_ext(CL, on(f.contact[0], p.contact_current));
        net.set_ext(CR, on(f.contact[1], p.contact_current));
        net.set_ext(DL, p.distance_gain * f64::from(f.distance[0]));
        net.set_ext(DR, p.distance_gain * f64::from(f.distance[1]));
        for (k, s) in f.colours.iter().enumerate() {
            net.set_ext(
                network::module_neuron(k, TLC),
                on(s.touch[0], p.touch_current),
            );
            net.set_ext(
                network::module_neuron(k, TRC),
                on(s.touch[1], p.touch_current),
            );
            for j in 0..3 {
                net.set_ext(
                    network::module_neuron(k, V0 + j),
                    vision_current(p, s.vision[j]),
                );
            }
        }
        // Exploration: one noise sample per motor neuron per robot step, left first.
        self.noise = [
            p.motor_noise * uniform_pm1(&mut self.rng),
            p.motor_noise * uniform_pm1(&mut self.rng),
        ];
        net.set_ext(o.mln, self.noise[0]);
        net.set_ext(o.mrn, self.noise[1]);
        for (k, s) in f.colours.iter().enumerate() {
            let learn = match p.stdp_gate {
                StdpGate::Always => true,
                StdpGate::TargetSensor => s.touch[0] || s.touch[1],
            };
            for j in 0..3 {
                self.net.learn[network::module_neuron(k, V0 + j)] = learn;
            }
        }

        self.net.run_window();

        for k in 0..self.colours.len() {
            let n = self.net.spikes_step[network::module_neuron(k, TLC)]
                + self.net.spikes_step[network::module_neuron(k, TRC)];
            for _ in 0..n {
                self.adapt.on_target_spike(k);
            }
        }
        let wheel = |n: u32| {
            let s = p.wheel_base_speed + p.wheel_gain * f64::from(n);
            s.clamp(-p.wheel_max_speed, p.wheel_max_speed) as f32
        };
        self.wheels = [
            wheel(self.net.spikes_step[o.mln]),
            wheel(self.net.spikes_step[o.mrn]),
        ];
        if p.exploration == Exploration::Scan {
            // "In view" is what this brain sees: a vision neuron fired (an inactivated module
            // is blind). Avoidance keeps its priority over the scan.
            let spiked = |i: usize| self.net.spikes_step[i] > 0;
            let seen = (0..self.colours.len())
                .any(|k| (0..3).any(|j| spiked(network::module_neuron(k, V0 + j))));
            let avoiding = [CL, CR, DL, DR].into_iter().any(spiked);
            if seen || avoiding {
                self.scan_phase = 0;
            } else {
                if self.scan_phase < p.scan_steps {
                    let s = p.scan_speed as f32;
                    self.wheels = [-s, s];
                }
                self.scan_phase =
                    (self.scan_phase + 1) % p.scan_steps.saturating_add(p.scan_wander_steps);
            }
        }

        // Signals after the window: a target touched in this frame counts for a reward
        // delivered with it.
        let mut changed = false;
        for &r in &f.signals {
            changed |= self.adapt.apply_signal(f64::from(r));
        }
        if changed {
            for (k, &b) in self.adapt.bias.iter().enumerate() {
                for j in 0..3 {
                    self.net.set_bias(network::module_neuron(k, V0 + j), b);
                }
            }
        }
        self.adapt.end_step();
        self.tick = Some(f.tick);
        Ok(MotorCommand {
            protocol_version: PROTOCOL_VERSION,
            tick: f.tick,
            robot: self.robot.clone(),
            epoch: f.epoch,
            left: self.wheels[0],
            right: self.wheels[1],
            bias: Some(self.adapt.bias.clone()),
        })
    }

    /// Set every module bias (clamped to the bounds), e.g. to probe a partly adapted robot.
    pub fn set_bias(&mut self, bias: &[f64]) {
        for (k, (b, &x)) in self.adapt.bias.iter_mut().zip(bias).enumerate() {
            *b = x.clamp(self.params.bias_min, self.params.bias_max);
            for j in 0..3 {
                self.net.set_bias(network::module_neuron(k, V0 + j), *b);
            }
        }
    }

    fn neuron_snapshot(&self, info: &NeuronInfo, with_trace: bool) -> NeuronSnapshot {
        let module = info.module.map(|m| self.colours[m].clone());
        match info.slot {
            Slot::TaN(m) => NeuronSnapshot {
                name: info.name.clone(),
                role: info.role.into(),
                module,
                v: self.adapt.eligibility[m],
                u: 0.0,
                bias: 0.0,
                input: 0.0,
                spikes_last_step: 0,
                spikes_total: 0,
                spike_times_ms: Vec::new(),
                trace: None,
                trace_dt_ms: None,
            },
            Slot::Net(i) => {
                let dt = self.net.dt();
                let spike_times_ms = self
                    .net
                    .spike_log
                    .iter()
                    .filter(|&&(n, _)| n as usize == i)
                    .map(|&(_, s)| (f64::from(s + 1) * dt) as f32)
                    .collect();
                let (trace, trace_dt_ms) = if with_trace && self.tick.is_some() {
                    let n = self.net.len();
                    let trace = self.net.trace();
                    let t: Vec<f32> = trace.chunks_exact(n).map(|row| row[i]).collect();
                    (Some(t), Some(self.params.trace_dt_ms as f32))
                } else {
                    (None, None)
                };
                NeuronSnapshot {
                    name: info.name.clone(),
                    role: info.role.into(),
                    module,
                    v: self.net.v().get(i),
                    u: self.net.u().get(i),
                    bias: self.net.bias().get(i),
                    input: self.net.input().get(i),
                    spikes_last_step: self.net.spikes_step[i],
                    spikes_total: self.net.spikes_total[i],
                    spike_times_ms,
                    trace,
                    trace_dt_ms,
                }
            }
        }
    }
}

impl Brain for SpikingBrain {
    /// See the module doc for what happens to a frame that does not fit.
    fn step(&mut self, frame: &SensorFrame) -> MotorCommand {
        match self.try_step(frame) {
            Ok(cmd) => cmd,
            Err(e) => {
                self.rejected += 1;
                self.last_error = Some(e);
                MotorCommand::stopped(frame.tick, &self.robot)
            }
        }
    }

    fn biases(&self) -> Vec<f64> {
        self.adapt.bias.clone()
    }

    /// `trace_of` names any Izhikevich neuron: its membrane potential over the last step, one
    /// sample per `trace_dt_ms` (the value at the end of each interval, or `v_peak` if it spiked
    /// within it). T_aN neurons and unknown names get no trace.
    fn snapshot(&self, trace_of: Option<&str>) -> BrainSnapshot {
        BrainSnapshot {
            tick: self.tick,
            colours: self.colours.clone(),
            bias: self.adapt.bias.clone(),
            neurons: self
                .neurons
                .iter()
                .map(|n| self.neuron_snapshot(n, trace_of == Some(n.name.as_str())))
                .collect(),
            synapses: (0..self.net.syn_w.len())
                .map(|s| SynapseSnapshot {
                    pre: self.net_names[self.net.syn_pre[s] as usize].clone(),
                    post: self.net_names[self.net.syn_post[s] as usize].clone(),
                    weight: self.net.syn_w[s],
                    plastic: self.net.syn_plastic[s],
                })
                .collect(),
        }
    }

    fn hash_state(&self, h: &mut StateHasher) {
        h.str("swarmstep-sdk/SpikingBrain/v1");
        // Parameters shape every future step; serde_json prints floats exactly (shortest
        // round-trip form), so equal params give equal text.
        h.str(&serde_json::to_string(&self.params).unwrap_or_default());
        h.str(&self.robot);
        h.u64(self.colours.len() as u64);
        for c in &self.colours {
            h.str(c);
        }
        h.bool(self.tick.is_some());
        h.u64(self.tick.unwrap_or(0));
        let n = &self.net;
        for xs in n.state_columns() {
            h.u64(xs.len() as u64);
            xs.iter().for_each(|x| h.f64(x));
        }
        h.u64(n.syn_w.len() as u64);
        n.syn_w.iter().for_each(|&x| h.f64(x));
        n.spikes_step.iter().for_each(|&c| h.u64(u64::from(c)));
        n.spikes_total.iter().for_each(|&c| h.u64(c));
        self.adapt.bias.iter().for_each(|&x| h.f64(x));
        self.adapt.eligibility.iter().for_each(|&x| h.f64(x));
        h.bytes(&self.rng.get_seed());
        h.u64(self.rng.get_stream());
        let pos = self.rng.get_word_pos();
        h.u64(pos as u64);
        h.u64((pos >> 64) as u64);
        self.noise.iter().for_each(|&x| h.f64(x));
        self.wheels.iter().for_each(|&x| h.f32(x));
        h.u64(u64::from(self.scan_phase));
        h.u64(self.rejected);
    }
}

/// Input current of a vision neuron for a sector fill `f` (see `BrainParams::vision_floor`).
pub fn vision_current(p: &BrainParams, f: f32) -> f64 {
    if f > 0.0 {
        p.vision_gain * (p.vision_floor + (1.0 - p.vision_floor) * f64::from(f))
    } else {
        0.0
    }
}

/// Pinned digests of whole runs: every state variable, command, spike, trace sample and input
/// current of every robot step, for several parameter sets and colour counts. The digests were
/// taken from the plain one-neuron-at-a-time integration; any change to the network's
/// arithmetic that moves a single bit fails here.
#[cfg(test)]
mod golden_tests {
    use super::*;
    use swarmstep_proto::ColourSense;
    use swarmstep_proto::brain::{AdaptationRule, Inactivation};

    const COLOURS: [&str; 6] = ["blue", "red", "yellow", "violet", "green", "cyan"];

    fn frame(robot: &str, colours: usize, t: u64) -> SensorFrame {
        // A deterministic script exercising vision, touches (and so STDP), obstacles, contacts,
        // rewards, punishments and long quiet stretches (traces and currents decay into the
        // subnormal range and stick there).
        let quiet = (120..260).contains(&t) || (400..470).contains(&t);
        let k = (t / 5 % colours as u64) as usize;
        let fill = (t % 5) as f32 * 0.25;
        let colours = (0..colours)
            .map(|c| ColourSense {
                colour: COLOURS[c].to_string(),
                vision: if quiet || c != k {
                    [0.0; 3]
                } else {
                    [fill, 1.0 - fill, (t % 3) as f32 * 0.3]
                },
                touch: if !quiet && c == k && t % 5 == 4 {
                    [true, t.is_multiple_of(2)]
                } else {
                    [false; 2]
                },
            })
            .collect();
        let mut signals = Vec::new();
        if t % 20 == 19 {
            signals.push(1.0);
        }
        if t.is_multiple_of(37) {
            signals.extend([-0.5, 1.0]);
        }
        SensorFrame {
            protocol_version: PROTOCOL_VERSION,
            tick: t,
            robot: robot.into(),
            epoch: 0,
            contact: if quiet {
                [false; 2]
            } else {
                [t.is_multiple_of(11), t.is_multiple_of(13)]
            },
            distance: if quiet {
                [0.0; 2]
            } else {
                [
                    if t.is_multiple_of(7) { 0.9 } else { 0.0 },
                    (t % 3) as f32 * 0.2,
                ]
            },
            colours,
            signals,
        }
    }

    /// SHA-256 over everything the brain exposes after every step of the script.
    fn run_digest(params: &BrainParams, colours: usize, seed: u64, steps: u64) -> String {
        let names: Vec<String> = COLOURS[..colours].iter().map(|c| c.to_string()).collect();
        let mut b = SpikingBrain::new(params, &names, "g1", seed).expect("valid brain");
        let mut h = Sha256::new();
        for t in 0..steps {
            let cmd = b.step(&frame("g1", colours, t));
            h.update(cmd.left.to_bits().to_le_bytes());
            h.update(cmd.right.to_bits().to_le_bytes());
            h.update(b.state_digest().expect("local").as_bytes());
            for &(n, s) in &b.net.spike_log {
                h.update(n.to_le_bytes());
                h.update(s.to_le_bytes());
            }
            for x in &b.net.trace() {
                h.update(x.to_bits().to_le_bytes());
            }
        }
        hex::encode(h.finalize())
    }

    fn variants() -> Vec<(&'static str, BrainParams, usize)> {
        let d = BrainParams::default;
        vec![
            ("default, 4 colours", d(), 4),
            (
                "naive, STDP always, tau+ != tau-",
                BrainParams {
                    stdp_enabled: true,
                    cs_weights: CsWeights::Naive,
                    stdp_gate: StdpGate::Always,
                    stdp_tau_plus_ms: 15.0,
                    stdp_tau_minus_ms: 25.0,
                    ..d()
                },
                4,
            ),
            (
                "strong inhibition onto the v floor, 3 colours",
                BrainParams {
                    w_contact_inh: -900.0,
                    w_distance_inh: -700.0,
                    v_floor: -80.0,
                    motor_noise: 6.0,
                    ..d()
                },
                3,
            ),
            (
                "coarse step, 1 colour",
                BrainParams {
                    stdp_enabled: true,
                    dt_ms: 0.5,
                    trace_dt_ms: 2.0,
                    window_ms: 200.0,
                    stdp_gate: StdpGate::Always,
                    ..d()
                },
                1,
            ),
            ("six colours", d(), 6),
            (
                "the first version: STDP on",
                BrainParams {
                    stdp_enabled: true,
                    ..d()
                },
                2,
            ),
            (
                "module inactivation",
                BrainParams {
                    inactivation: Inactivation::Module,
                    ..d()
                },
                4,
            ),
            (
                "balanced rule, 6 colours",
                BrainParams {
                    adaptation_rule: AdaptationRule::Balanced,
                    ..d()
                },
                6,
            ),
            (
                "no adaptation (the control)",
                BrainParams {
                    adaptation_rule: AdaptationRule::None,
                    ..d()
                },
                4,
            ),
            (
                "scan exploration",
                BrainParams {
                    exploration: Exploration::Scan,
                    scan_steps: 3,
                    scan_wander_steps: 2,
                    ..d()
                },
                3,
            ),
        ]
    }

    #[test]
    fn runs_reproduce_their_pinned_digests() {
        let pinned = PINNED;
        let got: Vec<String> = variants()
            .iter()
            .enumerate()
            .map(|(i, (_, p, k))| run_digest(p, *k, 11 + i as u64, 520))
            .collect();
        let names: Vec<&str> = variants().iter().map(|v| v.0).collect();
        assert_eq!(got, pinned, "digests of {names:?}");
    }

    /// Changed on purpose with `adaptation_rule`, `inactivation`, `exploration` and the frozen
    /// STDP default: new parameters enter the digest (the hash covers the parameters' JSON),
    /// the default variant now runs with STDP frozen, and the last four variants are new.
    const PINNED: [&str; 10] = [
        "2f72b25f9216e4ed22646be2180f3f3634576331d0c295f841f2d9a151100d76",
        "dc55369309ad828e69c8c91d6f3dd94341fe6f6dcf448d47f3ca5120ea26d8b1",
        "22fcde4690404f338ac1717cf03c3f143a54988be4afceae8f572447e8a8948e",
        "f28a50c11a0aa2397ff36f11ae56c790e153fe18a496f43031c54e904dfed46c",
        "1f1676e8ed94f0a97196ea79c1fce5ea415d5362ebd16e9032407e5c0ffc84df",
        "1b563390075c1c854dd1364b79ac00c69d4e8e946a97dd04eec5469a2fdf284c",
        "3c5b4b446eec9713005c2c26e2c246161b946c309e4d21b62629545db75a60cc",
        "17ef0616e3cff9ee5d66cf95db340c4cce5932c560cf000de68d017165b305d7",
        "887ed1fc4ed232a4ae5a1aa8e0c93681d2909629291f8f5e7f82b75deae9f6cf",
        "a493cf63c100c67cbcf2598cf336f8a527c5f4705db27568184249425ac35580",
    ];
}
