//! Parameters of the reference spiking brain (MODEL.md §2–4): every number the paper gives and
//! every value it leaves open **(assumed)**, in one serde struct a scenario can carry.
//!
//! Units: time in ms (neural time), currents in the dimensionless units of the Izhikevich
//! equation (the paper's "bias current" 20, 22, 14 are in these units), wheel speeds in m/s.
//! Every field is documented with its source: **paper** (printed in the paper, with the typo
//! resolutions of MODEL.md) or **assumed** (the paper leaves it open; chosen here, tunable).
//! The values marked *tuned* were chosen by running the network (see `swarmstep-sdk`'s
//! `examples/wheels.rs`) so that the robot wanders, approaches and avoids as MODEL.md §3 asks.

use crate::error::ConfigError;
use serde::{Deserialize, Serialize};

/// Which weights the plastic CS synapses (vision → VISLN/VISRN) start from.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, Default)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
#[serde(rename_all = "snake_case", deny_unknown_fields)]
pub enum CsWeights {
    /// The output of the SDK's deterministic pre-training routine, checked in as
    /// `client-sdk/data/pretrained_weights.json` (the paper's "pre-learned paths").
    #[default]
    Pretrained,
    /// Every CS synapse at `cs_w_naive`: vision alone does not steer (before pre-training).
    Naive,
    /// Explicit weights per sector `[V0, V1, V2]` onto each interneuron, the same for every
    /// colour module (the modules are replicas of one another).
    Explicit {
        to_visln: [f64; 3],
        to_visrn: [f64; 3],
    },
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
#[serde(deny_unknown_fields, default)]
pub struct BrainParams {
    // --- Time -----------------------------------------------------------------------------
    /// Neural time integrated per robot step (ms); sensor currents are held constant over it.
    /// **Assumed** (MODEL.md §3 suggests 300).
    pub window_ms: f64,
    /// Forward-Euler step (ms). **Paper** (Izhikevich's own step): 0.25.
    pub dt_ms: f64,
    /// Sampling interval of the membrane trace a snapshot can return (ms); a whole multiple of
    /// `dt_ms` that divides `window_ms`. **Assumed**: 1.
    pub trace_dt_ms: f64,

    // --- Izhikevich neuron (MODEL.md §2) ---------------------------------------------------
    /// Recovery time scale. **Paper**: 0.02.
    pub izh_a: f64,
    /// Recovery sensitivity. **Paper**: −0.1 (class I).
    pub izh_b: f64,
    /// Reset potential (mV). **Paper**: −55.
    pub izh_c: f64,
    /// Recovery increment after a spike. **Paper**: 6.
    pub izh_d: f64,
    /// Spike cut-off (mV): a spike when `v ≥ v_peak` after both Euler updates. **Paper**
    /// prints 0.03; read 30 mV (MODEL.md §2).
    pub v_peak: f64,
    /// Floor of the membrane potential (mV), an integration guard. **Assumed**: −100. Current-
    /// based synapses have no reversal potential, so strong inhibition (several avoidance
    /// synapses at once) can drive `v` so low that the quadratic term makes forward Euler at
    /// 0.25 ms unstable: `v` overshoots past 30 mV and the *inhibited* neuron fires at full
    /// rate. Below the lowest resting point of any bias in use (−87.5 mV at bias 0), so it
    /// never touches the paper's dynamics.
    pub v_floor: f64,

    // --- Threshold adaptation (MODEL.md §4) ------------------------------------------------
    /// Activation conductance: the module bias current is `g_a · V_thresh`. **Paper**: 1.
    /// Bounds and start values below are bias *currents*; the deltas are in V_thresh units.
    pub g_a: f64,
    /// Start value of every module bias `B_k` (current). **Paper**: 20.
    pub bias_init: f64,
    /// Lower saturation of `B_k`. **Paper**: 0.
    pub bias_min: f64,
    /// Upper saturation of `B_k`; must stay below the rheobase (22.5625) so a vision neuron
    /// never fires without a stimulus. **Paper**: 22.
    pub bias_max: f64,
    /// Inactivation current: a module with `B_k ≤ i_ina` is inactivated (its vision neurons
    /// cannot fire even at full input). In [bias_min, bias_init). **Paper**: 14.
    pub i_ina: f64,
    /// ΔV_D: depolarisation of each charged (visited) module on reward r = +1. **Paper**: 1.8.
    pub delta_vd: f64,
    /// ΔV_H: hyperpolarisation of every other module per charged module on reward r = +1.
    /// **Paper**: −0.6.
    pub delta_vh: f64,
    /// Charge added to the eligibility trace of T_aN_k per spike of TLC_k or TRC_k.
    /// **Assumed**: 1.
    pub tan_charge: f64,
    /// T_aN_k counts as charged when its trace is above this (`V_TN > V_TNthresh`).
    /// **Assumed**: 0.5, i.e. one target-sensor spike charges it.
    pub tan_threshold: f64,
    /// Factor the trace is multiplied by after every robot step, in [0, 1]. **Assumed**: 1,
    /// a latch that holds until the next signal clears it (MODEL.md §4).
    pub tan_decay: f64,
    /// How a signal changes the biases (MODEL.md §4): `paper` (ΔV_D on each charged module,
    /// ΔV_H on every other one, per charged module), `balanced` (each charged module gains
    /// ΔV_D and the others lose ΔV_D/(n − 1) each, so a robot's total bias is kept for any
    /// number n of colours; `delta_vh` is not used), `team` (the paper's rule with ΔV_H chosen
    /// from the team, −ΔV_D/(2k − 1) for k = n/R colours per robot: −0.6 for the paper's two
    /// robots and four colours, −1.8 when every robot is to keep one colour; `delta_vh` is not
    /// used; needs R ≤ n) or `none` (biases never adapt: the control team of the
    /// team-performance study). Default `paper`.
    pub adaptation_rule: AdaptationRule,
    /// What an inactivated module (`B_k ≤ i_ina`) still does (MODEL.md §4): `vision` (its
    /// vision neurons, the ones the bias acts on, are silent; a target it bumps into blind
    /// still charges its T_aN through the target sensors) or `module` (its target sensors no
    /// longer charge its T_aN either: the module as a whole is "no longer sensitive to external
    /// stimuli"). Default `vision`: measured, `module` can lose a colour for good — once no
    /// robot's module for it is above I_ina, nobody can be charged for it again — while
    /// `vision` recovers (MODEL.md §4).
    pub inactivation: Inactivation,

    // --- Sensor encoding (MODEL.md §3, all assumed) -----------------------------------------
    /// Bias of the contact, distance and target-sensor neurons: just below the rheobase so
    /// they are silent without a stimulus and respond to a small one. **Assumed**: 20.
    pub sensor_bias: f64,
    /// Input current of a contact neuron while its contact sensor is on. **Assumed**: 20
    /// (total 40: a fast, ~22 spikes per 300 ms train).
    pub contact_current: f64,
    /// Input current of a distance neuron per unit proximity (`gain · p`, p in [0, 1]).
    /// **Assumed**: 20 (fires for p above ~0.13).
    pub distance_gain: f64,
    /// Input current of a target-sensor neuron TLC/TRC while its sensor is on. **Assumed**: 20.
    pub touch_current: f64,
    /// Input current of a vision neuron at full sector fill (`gain · f`). **Assumed**: 8; must
    /// stay below rheobase − `i_ina` (8.5625) so a bias at or below I_ina silences vision.
    pub vision_gain: f64,
    /// Share of `vision_gain` given by the mere presence of the target in a sector: the input is
    /// `gain · (floor + (1 − floor) · f)` for a fill `f > 0`, and 0 when the sector is empty.
    /// **Assumed**, tuned: 0.4. With a purely linear encoding (floor 0) a robot at the start bias
    /// 20 is blind to a target more than about 1.4 m away — it would find targets by wandering
    /// alone, unlike the paper's Fig. 9a where both robots are drawn to every target across the
    /// arena. With 0.4, bias 20 sees the target anywhere in range, bias 18 within about 1.6 m,
    /// bias 16 within about 0.7 m, and bias 14 never: the reach of vision shrinks with the bias.
    pub vision_floor: f64,
    /// Bias of the interneurons VISLN/VISRN. **Assumed**, tuned: 10 (a strong synaptic kick
    /// fires them, the naive CS weight does not).
    pub interneuron_bias: f64,
    /// Tonic drive of the motor neurons MLN/MRN (their bias): with nothing sensed the robot
    /// wanders forward. **Assumed**, tuned: 34 (about 14 spikes per 300 ms).
    pub motor_tonic: f64,
    /// Half-width of the uniform noise current added to each motor neuron, drawn once per
    /// robot step from the robot's seeded RNG: the random heading drift of exploration.
    /// **Assumed**, tuned: 1.5.
    pub motor_noise: f64,
    /// How a robot with no target in view explores (MODEL.md §3): `wander` (the paper's
    /// "random motion": tonic drive plus noise) or `scan` (an extension after the paper's own
    /// suggestion: first turn in place for `scan_steps` robot steps, then wander for
    /// `scan_wander_steps`, and again, until a target comes into view). Default `wander`.
    pub exploration: Exploration,
    /// Scan: robot steps of one turn in place. **Assumed**: 6 (at 0.1 m/s per wheel and the
    /// default 0.18 m wheel base, 1.1 rad per step: a full turn, no gap wider than the camera's
    /// 1.6 rad between two frames).
    pub scan_steps: u32,
    /// Scan: robot steps of wandering between two scans. **Assumed**: 6.
    pub scan_wander_steps: u32,
    /// Scan: wheel speed of the turn in place (m/s; left backwards, right forwards).
    /// **Assumed**: 0.1.
    pub scan_speed: f64,

    // --- Synapses (current-based, exponentially decaying; all assumed) --------------------
    /// Decay time constant of the synaptic current (ms). **Assumed**: 5.
    pub tau_syn_ms: f64,
    /// Decay time constant of inhibitory synaptic currents (ms). **Assumed**, tuned: 20 (a
    /// slow, GABA_B-like inhibition). With the excitatory 5 ms, an avoidance neuron's
    /// inhibition arrives in short pulses between which the other side's excitation fires the
    /// "inhibited" motor neuron anyway; the slower decay makes inhibition hold over a window.
    pub tau_syn_inh_ms: f64,
    /// Contact neuron → motor neuron on its own side (CL → MLN): turns away. **Assumed**.
    pub w_contact_exc: f64,
    /// Contact neuron → motor neuron on the other side (CL → MRN), negative: the far wheel
    /// backs up. **Assumed**.
    pub w_contact_inh: f64,
    /// Share of the cross inhibition that the RIGHT contact and distance sensors keep
    /// (`1 − avoid_asymmetry`). **Assumed**, tuned: 1.0 (the right sensors only excite the
    /// right wheel). With symmetric wiring a head-on contact (both sides at once, as in a
    /// corner) inhibits both wheels equally and the robot backs straight, then drives straight
    /// back in, trapped; the asymmetry makes it pivot right instead. A right contact alone still
    /// turns the robot left, by speeding up its right wheel.
    pub avoid_asymmetry: f64,
    /// Distance neuron → motor neuron on its own side (DL → MLN). **Assumed**.
    pub w_distance_exc: f64,
    /// Distance neuron → motor neuron on the other side (DL → MRN), negative. **Assumed**.
    pub w_distance_inh: f64,
    /// Contact and distance neurons → both interneurons, negative: avoidance overrides
    /// approach (MODEL.md §3, assumed mechanism). **Assumed**.
    pub w_avoid_vis: f64,
    /// Innate US path, target sensor → interneuron (TLC_k → VISRN, TRC_k → VISLN).
    /// **Assumed**: strong enough that one sensor spike fires the interneuron.
    pub w_target_vis: f64,
    /// Interneuron → motor neuron (VISLN → MLN, VISRN → MRN). **Assumed**, tuned.
    pub w_vis_motor: f64,
    /// Where the plastic CS weights (V0/V1/V2_k → VISLN/VISRN) start. Default: pre-trained.
    pub cs_weights: CsWeights,
    /// Naive CS weight: too small to fire an interneuron. **Assumed**: 2.
    pub cs_w_naive: f64,
    /// Upper bound of a CS weight under STDP. **Assumed**, tuned.
    pub cs_w_max: f64,

    // --- STDP (MODEL.md §3) ---------------------------------------------------------------
    /// Whether STDP acts on the CS synapses during the experiment. Default off: the paper's
    /// network "was already trained, using the STDP rule, only to outline the effect of
    /// specialization", so the pre-trained weights stay fixed; on, they drift and the division
    /// of labour with them (MODEL.md §3).
    pub stdp_enabled: bool,
    /// When STDP acts on module k's CS synapses. **Assumed**, tuned: `target_sensor` — only
    /// during robot steps in which one of module k's target sensors (the US) is stimulated,
    /// i.e. when the robot reaches a target of that colour; the vision spikes that preceded the
    /// US (their traces carry over from the previous step) are then paired with the US-driven
    /// interneuron burst. With `always`, vision that drives an interneuron by itself keeps
    /// potentiating every co-active sector's synapses (a target straddling two sectors fires
    /// both): after some tens of rewards all six CS weights of a favoured colour sit at
    /// `cs_w_max` and the robot no longer steers toward it, only speeds up.
    pub stdp_gate: StdpGate,
    /// A₊: potentiation amplitude (current units per pair). **Assumed**.
    pub stdp_a_plus: f64,
    /// A₋: depression amplitude, slightly above A₊ (MODEL.md §3). **Assumed**.
    pub stdp_a_minus: f64,
    /// τ₊ (ms). **Assumed** (MODEL.md): 20.
    pub stdp_tau_plus_ms: f64,
    /// τ₋ (ms). **Assumed** (MODEL.md): 20.
    pub stdp_tau_minus_ms: f64,

    // --- Transduction (MODEL.md §3, assumed) ----------------------------------------------
    /// Wheel speed with a silent motor neuron (m/s); negative so an inhibited motor neuron
    /// backs its wheel up. **Assumed**, tuned: −0.1.
    pub wheel_base_speed: f64,
    /// Wheel speed per motor spike in one window (m/s). **Assumed**, tuned: 0.02.
    pub wheel_gain: f64,
    /// Wheel speeds are clamped to ±this (m/s); the arena's robot top speed. **Assumed**: 0.3.
    pub wheel_max_speed: f64,
}

impl Default for BrainParams {
    fn default() -> Self {
        BrainParams {
            window_ms: 300.0,
            dt_ms: 0.25,
            trace_dt_ms: 1.0,
            izh_a: 0.02,
            izh_b: -0.1,
            izh_c: -55.0,
            izh_d: 6.0,
            v_peak: 30.0,
            v_floor: -100.0,
            g_a: 1.0,
            bias_init: 20.0,
            bias_min: 0.0,
            bias_max: 22.0,
            i_ina: 14.0,
            delta_vd: 1.8,
            delta_vh: -0.6,
            tan_charge: 1.0,
            tan_threshold: 0.5,
            tan_decay: 1.0,
            adaptation_rule: AdaptationRule::Paper,
            inactivation: Inactivation::Vision,
            sensor_bias: 20.0,
            contact_current: 20.0,
            distance_gain: 20.0,
            touch_current: 20.0,
            vision_gain: 8.0,
            vision_floor: 0.4,
            interneuron_bias: 10.0,
            motor_tonic: 35.0,
            motor_noise: 1.5,
            exploration: Exploration::Wander,
            scan_steps: 6,
            scan_wander_steps: 6,
            scan_speed: 0.1,
            tau_syn_ms: 5.0,
            tau_syn_inh_ms: 20.0,
            w_contact_exc: 60.0,
            w_contact_inh: -200.0,
            avoid_asymmetry: 1.0,
            w_distance_exc: 40.0,
            w_distance_inh: -100.0,
            w_avoid_vis: -150.0,
            w_target_vis: 60.0,
            w_vis_motor: 60.0,
            cs_weights: CsWeights::Pretrained,
            cs_w_naive: 2.0,
            cs_w_max: 40.0,
            stdp_enabled: false,
            stdp_gate: StdpGate::TargetSensor,
            stdp_a_plus: 0.5,
            stdp_a_minus: 0.55,
            stdp_tau_plus_ms: 20.0,
            stdp_tau_minus_ms: 20.0,
            wheel_base_speed: -0.1,
            wheel_gain: 0.02,
            wheel_max_speed: 0.3,
        }
    }
}

/// Rheobase of the printed Izhikevich equation for recovery sensitivity `b`: the total current
/// above which `0.04v² + (5 − b)v + 140 + I = 0` has no root, i.e. no resting point.
pub fn rheobase(b: f64) -> f64 {
    let k = 5.0 - b;
    k * k / 0.16 - 140.0
}

fn err(field: &str, message: impl Into<String>) -> ConfigError {
    ConfigError {
        field: format!("brain.{field}"),
        message: message.into(),
    }
}

/// `x` is a whole multiple of `step` (both positive), up to rounding of decimal inputs.
fn is_multiple(x: f64, step: f64) -> bool {
    let n = (x / step).round();
    n >= 1.0 && (n * step - x).abs() <= 1e-9 * x
}

/// How a signal changes the module biases (see `BrainParams::adaptation_rule`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
#[serde(rename_all = "snake_case")]
pub enum AdaptationRule {
    /// ΔV_D on each charged module, ΔV_H on every other module, per charged module.
    #[default]
    Paper,
    /// ΔV_D on each charged module, −ΔV_D/(n − 1) on each of the n − 1 others.
    Balanced,
    /// The paper's rule with ΔV_H = −ΔV_D/(2k − 1), k = n/R colours per robot: the loss at
    /// which a colour two robots share neither grows nor falls (MODEL.md §4). Resolved into
    /// `paper` by [`crate::ScenarioConfig::brain_params`], which knows the team; a brain is
    /// always given the resolved parameters.
    Team,
    /// No change: the biases stay at `bias_init` (the control team).
    None,
}

/// What an inactivated module still does (see `BrainParams::inactivation`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
#[serde(rename_all = "snake_case")]
pub enum Inactivation {
    /// Vision silent only.
    #[default]
    Vision,
    /// Vision silent, and the target sensors no longer charge T_aN.
    Module,
}

/// How a robot explores with no target in view (see `BrainParams::exploration`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
#[serde(rename_all = "snake_case")]
pub enum Exploration {
    #[default]
    Wander,
    Scan,
}

/// When STDP is active on a module's CS synapses (see `BrainParams::stdp_gate`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
#[serde(rename_all = "snake_case")]
pub enum StdpGate {
    /// In every robot step.
    Always,
    /// Only in robot steps in which the module's target sensors are stimulated.
    #[default]
    TargetSensor,
}

impl BrainParams {
    /// The current at which a neuron of these parameters starts to fire:
    /// `(5 − b)² / 0.16 − 140` (22.5625 for b = −0.1). Below it the neuron has a stable
    /// resting point; MODEL.md §2.
    pub fn rheobase(&self) -> f64 {
        rheobase(self.izh_b)
    }

    /// Euler steps per robot step.
    pub fn steps_per_window(&self) -> usize {
        (self.window_ms / self.dt_ms).round() as usize
    }

    /// Euler steps per membrane-trace sample.
    pub fn steps_per_trace_sample(&self) -> usize {
        (self.trace_dt_ms / self.dt_ms).round() as usize
    }

    /// Every number of the parameters that must be finite, by field name (and the derived
    /// rheobase). A test holds it to the struct: every `f64` field is in it.
    fn finite_fields(&self) -> [(&'static str, f64); 49] {
        [
            ("window_ms", self.window_ms),
            ("dt_ms", self.dt_ms),
            ("trace_dt_ms", self.trace_dt_ms),
            ("izh_a", self.izh_a),
            ("izh_b", self.izh_b),
            ("izh_c", self.izh_c),
            ("izh_d", self.izh_d),
            ("v_peak", self.v_peak),
            ("v_floor", self.v_floor),
            ("g_a", self.g_a),
            ("bias_init", self.bias_init),
            ("bias_min", self.bias_min),
            ("bias_max", self.bias_max),
            ("i_ina", self.i_ina),
            ("delta_vd", self.delta_vd),
            ("delta_vh", self.delta_vh),
            ("tan_charge", self.tan_charge),
            ("tan_threshold", self.tan_threshold),
            ("tan_decay", self.tan_decay),
            ("sensor_bias", self.sensor_bias),
            ("contact_current", self.contact_current),
            ("distance_gain", self.distance_gain),
            ("touch_current", self.touch_current),
            ("vision_gain", self.vision_gain),
            ("vision_floor", self.vision_floor),
            ("interneuron_bias", self.interneuron_bias),
            ("motor_tonic", self.motor_tonic),
            ("motor_noise", self.motor_noise),
            ("tau_syn_ms", self.tau_syn_ms),
            ("tau_syn_inh_ms", self.tau_syn_inh_ms),
            ("w_contact_exc", self.w_contact_exc),
            ("w_contact_inh", self.w_contact_inh),
            ("avoid_asymmetry", self.avoid_asymmetry),
            ("w_distance_exc", self.w_distance_exc),
            ("w_distance_inh", self.w_distance_inh),
            ("w_avoid_vis", self.w_avoid_vis),
            ("w_target_vis", self.w_target_vis),
            ("w_vis_motor", self.w_vis_motor),
            ("cs_w_naive", self.cs_w_naive),
            ("cs_w_max", self.cs_w_max),
            ("stdp_a_plus", self.stdp_a_plus),
            ("stdp_a_minus", self.stdp_a_minus),
            ("stdp_tau_plus_ms", self.stdp_tau_plus_ms),
            ("stdp_tau_minus_ms", self.stdp_tau_minus_ms),
            ("wheel_base_speed", self.wheel_base_speed),
            ("wheel_gain", self.wheel_gain),
            ("wheel_max_speed", self.wheel_max_speed),
            ("scan_speed", self.scan_speed),
            ("rheobase", self.rheobase()),
        ]
    }

    /// Check every field; errors name the field as `brain.<field>`.
    pub fn validate(&self) -> Result<(), ConfigError> {
        for (field, x) in self.finite_fields() {
            if !x.is_finite() {
                return Err(err(field, format!("must be a finite number, got {x}")));
            }
        }
        let positive: [(&str, f64); 10] = [
            ("tau_syn_inh_ms", self.tau_syn_inh_ms),
            ("window_ms", self.window_ms),
            ("dt_ms", self.dt_ms),
            ("trace_dt_ms", self.trace_dt_ms),
            ("izh_a", self.izh_a),
            ("g_a", self.g_a),
            ("tau_syn_ms", self.tau_syn_ms),
            ("stdp_tau_plus_ms", self.stdp_tau_plus_ms),
            ("stdp_tau_minus_ms", self.stdp_tau_minus_ms),
            ("wheel_max_speed", self.wheel_max_speed),
        ];
        for (field, x) in positive {
            if x <= 0.0 {
                return Err(err(field, format!("must be > 0, got {x}")));
            }
        }
        if self.dt_ms > 1.0 {
            return Err(err(
                "dt_ms",
                format!(
                    "{} ms is too coarse for forward Euler on this model; use ≤ 1 (0.25 is the paper's)",
                    self.dt_ms
                ),
            ));
        }
        if !is_multiple(self.window_ms, self.dt_ms) {
            return Err(err(
                "window_ms",
                format!(
                    "{} ms is not a whole multiple of dt_ms = {} ms; pick e.g. 300 with dt 0.25",
                    self.window_ms, self.dt_ms
                ),
            ));
        }
        if self.window_ms / self.dt_ms > 1.0e6 {
            return Err(err(
                "window_ms",
                "more than 10^6 Euler steps per robot step; shorten the window",
            ));
        }
        if !is_multiple(self.trace_dt_ms, self.dt_ms) {
            return Err(err(
                "trace_dt_ms",
                format!(
                    "{} ms is not a whole multiple of dt_ms = {} ms",
                    self.trace_dt_ms, self.dt_ms
                ),
            ));
        }
        if !self
            .steps_per_window()
            .is_multiple_of(self.steps_per_trace_sample())
        {
            return Err(err(
                "trace_dt_ms",
                format!(
                    "{} ms does not divide window_ms = {} ms",
                    self.trace_dt_ms, self.window_ms
                ),
            ));
        }
        if self.izh_c >= self.v_peak {
            return Err(err(
                "izh_c",
                format!(
                    "the reset {} must lie below v_peak = {}",
                    self.izh_c, self.v_peak
                ),
            ));
        }
        if self.bias_min > self.bias_max {
            return Err(err(
                "bias_min",
                format!(
                    "bounds inverted: bias_min {} > bias_max {}",
                    self.bias_min, self.bias_max
                ),
            ));
        }
        if self.bias_init < self.bias_min || self.bias_init > self.bias_max {
            return Err(err(
                "bias_init",
                format!(
                    "{} lies outside [bias_min, bias_max] = [{}, {}]",
                    self.bias_init, self.bias_min, self.bias_max
                ),
            ));
        }
        if self.bias_max >= self.rheobase() {
            return Err(err(
                "bias_max",
                format!(
                    "{} is at or above the rheobase {:.4}: vision neurons would fire with nothing in view; keep it below (paper: 22)",
                    self.bias_max,
                    self.rheobase()
                ),
            ));
        }
        if self.i_ina < self.bias_min || self.i_ina >= self.bias_init {
            return Err(err(
                "i_ina",
                format!(
                    "{} must lie in [bias_min, bias_init) = [{}, {}): at or above the start bias every module would start inactivated",
                    self.i_ina, self.bias_min, self.bias_init
                ),
            ));
        }
        if !(0.0..=1.0).contains(&self.avoid_asymmetry) {
            return Err(err(
                "avoid_asymmetry",
                format!(
                    "{} must lie in [0, 1] (0 = symmetric avoidance)",
                    self.avoid_asymmetry
                ),
            ));
        }
        if self.v_floor >= self.izh_c {
            return Err(err(
                "v_floor",
                format!(
                    "{} must lie below the reset potential izh_c = {}",
                    self.v_floor, self.izh_c
                ),
            ));
        }
        if !(0.0..1.0).contains(&self.vision_floor) {
            return Err(err(
                "vision_floor",
                format!(
                    "{} must lie in [0, 1): the share of the vision input given by a target's mere presence",
                    self.vision_floor
                ),
            ));
        }
        if self.vision_gain < 0.0 || self.i_ina + self.vision_gain >= self.rheobase() {
            return Err(err(
                "vision_gain",
                format!(
                    "must lie in [0, rheobase − i_ina) = [0, {:.4}) so that a bias at I_ina silences vision; got {}",
                    self.rheobase() - self.i_ina,
                    self.vision_gain
                ),
            ));
        }
        if !(0.0..=1.0).contains(&self.tan_decay) {
            return Err(err(
                "tan_decay",
                format!("must lie in [0, 1] (1 = latch), got {}", self.tan_decay),
            ));
        }
        if self.tan_charge <= self.tan_threshold {
            return Err(err(
                "tan_charge",
                format!(
                    "one target-sensor spike ({}) must charge T_aN above tan_threshold ({})",
                    self.tan_charge, self.tan_threshold
                ),
            ));
        }
        let non_negative: [(&str, f64); 10] = [
            ("contact_current", self.contact_current),
            ("distance_gain", self.distance_gain),
            ("touch_current", self.touch_current),
            ("motor_noise", self.motor_noise),
            ("w_contact_exc", self.w_contact_exc),
            ("w_distance_exc", self.w_distance_exc),
            ("w_target_vis", self.w_target_vis),
            ("w_vis_motor", self.w_vis_motor),
            ("stdp_a_plus", self.stdp_a_plus),
            ("stdp_a_minus", self.stdp_a_minus),
        ];
        for (field, x) in non_negative {
            if x < 0.0 {
                return Err(err(
                    field,
                    format!("must be ≥ 0 (excitatory or an amplitude), got {x}"),
                ));
            }
        }
        let non_positive: [(&str, f64); 3] = [
            ("w_contact_inh", self.w_contact_inh),
            ("w_distance_inh", self.w_distance_inh),
            ("w_avoid_vis", self.w_avoid_vis),
        ];
        for (field, x) in non_positive {
            if x > 0.0 {
                return Err(err(
                    field,
                    format!("is an inhibitory weight and must be ≤ 0, got {x}"),
                ));
            }
        }
        if self.cs_w_max <= 0.0 {
            return Err(err(
                "cs_w_max",
                format!("must be > 0, got {}", self.cs_w_max),
            ));
        }
        if !(0.0..=self.cs_w_max).contains(&self.cs_w_naive) {
            return Err(err(
                "cs_w_naive",
                format!(
                    "must lie in [0, cs_w_max = {}], got {}",
                    self.cs_w_max, self.cs_w_naive
                ),
            ));
        }
        if let CsWeights::Explicit { to_visln, to_visrn } = &self.cs_weights {
            for (name, ws) in [("to_visln", to_visln), ("to_visrn", to_visrn)] {
                for (j, &w) in ws.iter().enumerate() {
                    if !w.is_finite() || w < 0.0 || w > self.cs_w_max {
                        return Err(err(
                            &format!("cs_weights.explicit.{name}[{j}]"),
                            format!("must lie in [0, cs_w_max = {}], got {w}", self.cs_w_max),
                        ));
                    }
                }
            }
        }
        if !self.scan_speed.is_finite()
            || self.scan_speed <= 0.0
            || self.scan_speed > self.wheel_max_speed
        {
            return Err(err(
                "scan_speed",
                format!(
                    "must lie in (0, wheel_max_speed = {}] m/s, got {}",
                    self.wheel_max_speed, self.scan_speed
                ),
            ));
        }
        if self.scan_steps == 0 {
            return Err(err(
                "scan_steps",
                "must be at least 1 (a scan of no steps is `exploration: wander`)",
            ));
        }
        if self.wheel_base_speed.abs() > self.wheel_max_speed {
            return Err(err(
                "wheel_base_speed",
                format!(
                    "|{}| exceeds wheel_max_speed {}",
                    self.wheel_base_speed, self.wheel_max_speed
                ),
            ));
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A new `f64` field cannot be left out of the finite check: the check's names are the
    /// struct's floating-point fields, as serde writes them (and the derived rheobase).
    #[test]
    fn every_float_field_is_checked_finite() {
        let value = serde_json::to_value(BrainParams::default()).expect("serialise");
        let floats: std::collections::BTreeSet<&str> = value
            .as_object()
            .expect("an object")
            .iter()
            .filter(|(_, v)| v.is_f64())
            .map(|(k, _)| k.as_str())
            .collect();
        let checked: std::collections::BTreeSet<&str> = BrainParams::default()
            .finite_fields()
            .iter()
            .map(|(k, _)| *k)
            .filter(|k| *k != "rheobase")
            .collect();
        assert!(floats.len() > 40, "{floats:?}");
        assert_eq!(floats, checked);
    }

    #[test]
    fn defaults_are_valid_and_rheobase_is_the_papers() {
        let p = BrainParams::default();
        assert_eq!(p.validate(), Ok(()));
        // 5.1² is not exact in binary: 22.56249999999997.
        assert!((p.rheobase() - 22.5625).abs() < 1e-12, "{}", p.rheobase());
        assert_eq!(p.steps_per_window(), 1200);
        assert_eq!(p.steps_per_trace_sample(), 4);
    }

    fn field_of(p: BrainParams) -> String {
        p.validate().expect_err("must be rejected").field
    }

    #[test]
    fn rejects_bad_values_naming_the_field() {
        let d = BrainParams::default;
        assert_eq!(field_of(BrainParams { dt_ms: 0.0, ..d() }), "brain.dt_ms");
        assert_eq!(
            field_of(BrainParams {
                dt_ms: -0.25,
                ..d()
            }),
            "brain.dt_ms"
        );
        assert_eq!(
            field_of(BrainParams {
                dt_ms: f64::NAN,
                ..d()
            }),
            "brain.dt_ms"
        );
        assert_eq!(
            field_of(BrainParams {
                window_ms: f64::INFINITY,
                ..d()
            }),
            "brain.window_ms"
        );
        assert_eq!(
            field_of(BrainParams {
                window_ms: 300.1,
                ..d()
            }),
            "brain.window_ms"
        );
        assert_eq!(
            field_of(BrainParams {
                trace_dt_ms: 0.3,
                ..d()
            }),
            "brain.trace_dt_ms"
        );
        assert_eq!(
            field_of(BrainParams {
                trace_dt_ms: 7.0,
                ..d()
            }),
            "brain.trace_dt_ms"
        );
        assert_eq!(
            field_of(BrainParams {
                bias_min: 23.0,
                ..d()
            }),
            "brain.bias_min"
        );
        assert_eq!(
            field_of(BrainParams {
                bias_init: 22.5,
                ..d()
            }),
            "brain.bias_init"
        );
        assert_eq!(
            field_of(BrainParams {
                bias_max: 22.6,
                bias_init: 20.0,
                ..d()
            }),
            "brain.bias_max"
        );
        assert_eq!(
            field_of(BrainParams {
                vision_gain: 8.6,
                ..d()
            }),
            "brain.vision_gain"
        );
        // I_ina above the start bias is blamed on itself, not on the vision gain it would also
        // make impossible.
        assert_eq!(field_of(BrainParams { i_ina: 25.0, ..d() }), "brain.i_ina");
        assert_eq!(field_of(BrainParams { i_ina: -1.0, ..d() }), "brain.i_ina");
        assert_eq!(field_of(BrainParams { i_ina: 20.0, ..d() }), "brain.i_ina");
        assert_eq!(
            field_of(BrainParams {
                scan_speed: 0.5,
                ..d()
            }),
            "brain.scan_speed"
        );
        assert_eq!(
            field_of(BrainParams {
                scan_steps: 0,
                ..d()
            }),
            "brain.scan_steps"
        );
        assert_eq!(
            field_of(BrainParams {
                tan_decay: 1.5,
                ..d()
            }),
            "brain.tan_decay"
        );
        assert_eq!(
            field_of(BrainParams {
                w_avoid_vis: 5.0,
                ..d()
            }),
            "brain.w_avoid_vis"
        );
        assert_eq!(
            field_of(BrainParams {
                cs_w_naive: 50.0,
                ..d()
            }),
            "brain.cs_w_naive"
        );
        assert_eq!(
            field_of(BrainParams {
                izh_b: f64::NAN,
                ..d()
            }),
            "brain.izh_b"
        );
        let explicit = CsWeights::Explicit {
            to_visln: [0.0, 1.0, 2.0],
            to_visrn: [1.0, -1.0, 0.0],
        };
        assert_eq!(
            field_of(BrainParams {
                cs_weights: explicit,
                ..d()
            }),
            "brain.cs_weights.explicit.to_visrn[1]"
        );
    }

    #[test]
    fn serde_defaults_and_unknown_fields() {
        let p: BrainParams = serde_json::from_str("{}").expect("empty object is all defaults");
        assert_eq!(p, BrainParams::default());
        let p: BrainParams =
            serde_json::from_str(r#"{"cs_weights": "naive", "window_ms": 200}"#).expect("partial");
        assert_eq!(p.cs_weights, CsWeights::Naive);
        assert_eq!(p.window_ms, 200.0);
        let p: BrainParams = serde_json::from_str(
            r#"{"cs_weights": {"explicit": {"to_visln": [0, 1, 2], "to_visrn": [2, 1, 0]}}}"#,
        )
        .expect("explicit weights");
        assert_eq!(
            p.cs_weights,
            CsWeights::Explicit {
                to_visln: [0.0, 1.0, 2.0],
                to_visrn: [2.0, 1.0, 0.0]
            }
        );
        assert!(serde_json::from_str::<BrainParams>(r#"{"window": 300}"#).is_err());
        let p: BrainParams = serde_json::from_str(
            r#"{"adaptation_rule": "balanced", "inactivation": "vision", "exploration": "scan"}"#,
        )
        .expect("options");
        assert_eq!(p.adaptation_rule, AdaptationRule::Balanced);
        assert_eq!(p.inactivation, Inactivation::Vision);
        assert_eq!(p.exploration, Exploration::Scan);
        assert!(serde_json::from_str::<BrainParams>(r#"{"adaptation_rule": "fair"}"#).is_err());
        let round: BrainParams =
            serde_json::from_str(&serde_json::to_string(&BrainParams::default()).expect("ser"))
                .expect("de");
        assert_eq!(round, BrainParams::default());
    }
}
