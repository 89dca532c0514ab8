//! Salience: how strongly each of the five behaviours bids for the motors, and how that bid
//! enters the basal ganglia.
//!
//! This module computes numbers only; it does not perceive (the perceptual sub-systems and the
//! motivations are computed elsewhere and passed in) and it does not select (see
//! [`crate::selection`]).
//!
//! # Salience (SPEC §8)
//!
//! Each channel `k` has five inputs, in this order: persistence, busy, perceptual A, perceptual
//! B, motivation ([`ChannelInputs`]). Its salience is the dot product of those inputs with the
//! channel's row of a 5 × 5 weight matrix ([`SalienceWeights`]); [`SalienceWeights::hand_picked`]
//! is the paper's table. Which signal is "perceptual A/B" and "motivation" differs per channel;
//! [`channel_inputs`] does that wiring from the named signals.
//!
//! Persistence is the thalamic positive feedback of a channel's own selection:
//! `p_k(t) = clamp(1 − y_GPi,k(t−1) / y_rest, 0, 1)` ([`persistence`]), with `y_rest` the GPi
//! output with all saliences 0 ([`crate::basal_ganglia::resting_gpi`], ≈ 0.1686 for five
//! channels). A suppressed channel (y_GPi above rest) gets 0, a fully disinhibited one 1.
//!
//! # How salience enters the model \[choice\]
//!
//! The GPR intrinsic model selects cleanly only for a winner input of roughly 0.6 to 1.15 (with
//! the other channels some 0.2 or more below it): above about 1.2 the winner's own STN drive
//! outgrows its D1 inhibition of the GPi (D1 saturates at 1), and when several channels are well
//! above 1 no channel is disinhibited at all. With the hand-picked weights the raw sums of the
//! channel that currently holds the motors (persistence weights 1.0–1.9 included) span about 1.5
//! to 3.6, so fed in raw they saturate the model and the robot would mostly do nothing.
//!
//! [`SalienceInput::DEFAULT`] is therefore a **linear scaling by 0.4** before the model. Why this
//! mapping and this factor:
//! - linear keeps the sign, the ranking and the *differences* between bids (a squashing function
//!   such as tanh would compress strong bids into near-ties, which the model resolves as "no
//!   action"; clipping to 1 makes them exact ties), so the weights keep their meaning and the
//!   salience-tuning GA sees a smooth landscape;
//! - 0.4 puts the strongest sum reachable with the hand-picked weights (cylinder-deposit with
//!   persistence, 3.6 → 1.44) just inside the band where the persistence loop limits itself: a
//!   slightly saturated winner's y_GPi rises a little, its persistence falls a little, and it
//!   settles with y_GPi of a few hundredths (tested: below 0.05), still below the selection's 0.1 "off" threshold (tested);
//! - and a bid without persistence, such as wall-seek's 0.9 raw (0.36 scaled) at the start of a
//!   run against cylinder-seek's 0.69, still wins from rest within half a second (tested): the
//!   persistence loop amplifies the partial disinhibition it causes, so a fresh behaviour can
//!   start.
//!
//! [`SalienceInput::Raw`], [`SalienceInput::Scale`], [`SalienceInput::Clip`] and
//! [`SalienceInput::Tanh`] are available for experiments.

use serde::{Deserialize, Serialize};
use thiserror::Error;

/// Number of channels (behaviours).
pub const CHANNEL_COUNT: usize = 5;
/// Number of salience inputs per channel.
pub const INPUTS_PER_CHANNEL: usize = 5;
/// Length of a salience genome: 5 channels × 5 inputs.
pub const SALIENCE_GENOME_LENGTH: usize = CHANNEL_COUNT * INPUTS_PER_CHANNEL;
/// The `behaviour` field of a salience genome file.
pub const SALIENCE_BEHAVIOUR_NAME: &str = "salience";

/// The five behaviours, in channel order (index 0..4).
#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord, Hash, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Channel {
    CylinderSeek,
    CylinderPickup,
    WallSeek,
    CornerSeek,
    CylinderDeposit,
}

impl Channel {
    /// Every channel in index order.
    pub const ALL: [Channel; CHANNEL_COUNT] = [
        Channel::CylinderSeek,
        Channel::CylinderPickup,
        Channel::WallSeek,
        Channel::CornerSeek,
        Channel::CylinderDeposit,
    ];

    /// The channel's index (0..4).
    pub fn index(self) -> usize {
        self as usize
    }

    /// The channel of an index, `None` beyond 4.
    pub fn from_index(index: usize) -> Option<Channel> {
        Channel::ALL.get(index).copied()
    }

    /// The behaviour's name, e.g. `"cylinder-seek"`.
    pub fn name(self) -> &'static str {
        match self {
            Channel::CylinderSeek => "cylinder-seek",
            Channel::CylinderPickup => "cylinder-pickup",
            Channel::WallSeek => "wall-seek",
            Channel::CornerSeek => "corner-seek",
            Channel::CylinderDeposit => "cylinder-deposit",
        }
    }

    /// The channel named `name` (as [`Channel::name`] spells it).
    pub fn from_name(name: &str) -> Option<Channel> {
        Channel::ALL
            .into_iter()
            .find(|channel| channel.name() == name)
    }
}

impl std::fmt::Display for Channel {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

/// The five inputs of one channel's salience, in weight order.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct ChannelInputs {
    /// Persistence in [0, 1] (see [`persistence`]).
    pub persistence: f64,
    /// Busy signal: 1 while the channel's fixed action pattern runs, else 0.
    pub busy: f64,
    /// First perceptual signal (±1).
    pub perceptual_a: f64,
    /// Second perceptual signal (±1).
    pub perceptual_b: f64,
    /// Motivation in [0, 1].
    pub motivation: f64,
}

impl ChannelInputs {
    /// The inputs as an array in weight order.
    pub fn to_array(self) -> [f64; INPUTS_PER_CHANNEL] {
        [
            self.persistence,
            self.busy,
            self.perceptual_a,
            self.perceptual_b,
            self.motivation,
        ]
    }
}

/// The named signals the salience table draws on: perceptual sub-systems (+1 present, −1
/// absent) and motivations in [0, 1].
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct SalienceSignals {
    pub wall_detect: f64,
    pub cylinder_detect: f64,
    pub corner_detect: f64,
    /// +1 when an object is held in the gripper.
    pub gripper_status: f64,
    pub fear: f64,
    pub hunger: f64,
}

/// Wires the named signals, per-channel persistence and busy signals to each channel's five
/// inputs as SPEC §8's table does:
///
/// | channel | perceptual A | perceptual B | motivation |
/// |---|---|---|---|
/// | cylinder-seek | gripper-status | cylinder-detect | hunger |
/// | cylinder-pickup | gripper-status | cylinder-detect | hunger |
/// | wall-seek | wall-detect | gripper-status | fear |
/// | corner-seek | wall-detect | gripper-status | fear |
/// | cylinder-deposit | gripper-status | corner-detect | hunger |
pub fn channel_inputs(
    signals: &SalienceSignals,
    persistence: &[f64; CHANNEL_COUNT],
    busy: &[f64; CHANNEL_COUNT],
) -> [ChannelInputs; CHANNEL_COUNT] {
    let s = signals;
    let wiring = |channel: Channel| -> (f64, f64, f64) {
        match channel {
            Channel::CylinderSeek | Channel::CylinderPickup => {
                (s.gripper_status, s.cylinder_detect, s.hunger)
            }
            Channel::WallSeek | Channel::CornerSeek => (s.wall_detect, s.gripper_status, s.fear),
            Channel::CylinderDeposit => (s.gripper_status, s.corner_detect, s.hunger),
        }
    };
    Channel::ALL.map(|channel| {
        let (perceptual_a, perceptual_b, motivation) = wiring(channel);
        ChannelInputs {
            persistence: persistence[channel.index()],
            busy: busy[channel.index()],
            perceptual_a,
            perceptual_b,
            motivation,
        }
    })
}

/// The persistence of a channel: `clamp(1 − y_GPi(t−1) / y_rest, 0, 1)`.
///
/// `resting_gpi` is `y_rest` ([`crate::basal_ganglia::resting_gpi`]); a non-positive or NaN
/// `y_rest` gives 0 (no feedback) rather than a division blow-up.
pub fn persistence(previous_gpi: f64, resting_gpi: f64) -> f64 {
    if resting_gpi.is_nan() || resting_gpi <= 0.0 {
        return 0.0;
    }
    let p = 1.0 - previous_gpi / resting_gpi;
    if p.is_nan() { 0.0 } else { p.clamp(0.0, 1.0) }
}

/// Errors building salience weights.
#[derive(Debug, Error, PartialEq)]
pub enum SalienceError {
    #[error("a salience genome has {SALIENCE_GENOME_LENGTH} weights, got {0}")]
    WrongLength(usize),
    #[error("salience weight {index} is not finite ({value})")]
    NotFinite { index: usize, value: f64 },
    #[error("expected a {SALIENCE_BEHAVIOUR_NAME:?} genome, got behaviour {0:?}")]
    WrongBehaviour(String),
    #[error("invalid salience weights JSON: {0}")]
    Json(String),
}

/// The 5 × 5 salience weights, `w[channel][input]`.
///
/// Serialised (JSON) as `{"behaviour": "salience", "weights": [25 values, row-major]}`, which is
/// also a valid `evo` genome file; reading accepts any object with a `weights` array of 25 and
/// an optional `behaviour` that, if present, must be `"salience"` (other fields are ignored).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(try_from = "SalienceWeightsFile", into = "SalienceWeightsFile")]
pub struct SalienceWeights {
    rows: [[f64; INPUTS_PER_CHANNEL]; CHANNEL_COUNT],
}

#[derive(Serialize, Deserialize)]
struct SalienceWeightsFile {
    #[serde(default, skip_serializing_if = "Option::is_none")]
    behaviour: Option<String>,
    weights: Vec<f64>,
}

impl TryFrom<SalienceWeightsFile> for SalienceWeights {
    type Error = SalienceError;

    fn try_from(file: SalienceWeightsFile) -> Result<SalienceWeights, SalienceError> {
        match file.behaviour {
            Some(behaviour) if behaviour != SALIENCE_BEHAVIOUR_NAME => {
                Err(SalienceError::WrongBehaviour(behaviour))
            }
            _ => SalienceWeights::from_genome(&file.weights),
        }
    }
}

impl From<SalienceWeights> for SalienceWeightsFile {
    fn from(weights: SalienceWeights) -> SalienceWeightsFile {
        SalienceWeightsFile {
            behaviour: Some(SALIENCE_BEHAVIOUR_NAME.to_owned()),
            weights: weights.to_genome().to_vec(),
        }
    }
}

impl Default for SalienceWeights {
    /// The hand-picked weights.
    fn default() -> SalienceWeights {
        SalienceWeights::hand_picked()
    }
}

impl SalienceWeights {
    /// The paper's hand-picked weights (SPEC §8 table).
    pub fn hand_picked() -> SalienceWeights {
        SalienceWeights {
            rows: [
                // persistence, busy, perceptual A, perceptual B, motivation
                [1.0, 0.0, -0.3, -0.3, 0.9], // cylinder-seek
                [1.5, 0.1, -0.3, 0.3, 0.9],  // cylinder-pickup
                [1.0, 0.0, -0.3, 0.3, 0.9],  // wall-seek
                [1.9, 0.0, 0.3, 0.3, 0.8],   // corner-seek
                [1.5, 0.1, 0.75, 0.75, 0.5], // cylinder-deposit
            ],
        }
    }

    /// Builds the weights from a 25-value genome, row-major `w[channel * 5 + input]`.
    pub fn from_genome(genome: &[f64]) -> Result<SalienceWeights, SalienceError> {
        if genome.len() != SALIENCE_GENOME_LENGTH {
            return Err(SalienceError::WrongLength(genome.len()));
        }
        if let Some((index, &value)) = genome.iter().enumerate().find(|(_, w)| !w.is_finite()) {
            return Err(SalienceError::NotFinite { index, value });
        }
        let mut rows = [[0.0; INPUTS_PER_CHANNEL]; CHANNEL_COUNT];
        for (index, &value) in genome.iter().enumerate() {
            rows[index / INPUTS_PER_CHANNEL][index % INPUTS_PER_CHANNEL] = value;
        }
        Ok(SalienceWeights { rows })
    }

    /// The 25-value genome, row-major `w[channel * 5 + input]`.
    pub fn to_genome(&self) -> [f64; SALIENCE_GENOME_LENGTH] {
        let mut genome = [0.0; SALIENCE_GENOME_LENGTH];
        for (index, value) in genome.iter_mut().enumerate() {
            *value = self.rows[index / INPUTS_PER_CHANNEL][index % INPUTS_PER_CHANNEL];
        }
        genome
    }

    /// One channel's five weights in input order.
    pub fn row(&self, channel: Channel) -> &[f64; INPUTS_PER_CHANNEL] {
        &self.rows[channel.index()]
    }

    /// The salience of one channel: the dot product of its weights and inputs.
    pub fn salience(&self, channel: Channel, inputs: &ChannelInputs) -> f64 {
        self.row(channel)
            .iter()
            .zip(inputs.to_array())
            .map(|(w, x)| w * x)
            .sum()
    }

    /// The raw salience of every channel (before [`SalienceInput`]).
    pub fn saliences(&self, inputs: &[ChannelInputs; CHANNEL_COUNT]) -> [f64; CHANNEL_COUNT] {
        Channel::ALL.map(|channel| self.salience(channel, &inputs[channel.index()]))
    }

    /// Parses JSON (see the type's docs for the accepted shape).
    pub fn from_json(text: &str) -> Result<SalienceWeights, SalienceError> {
        serde_json::from_str(text).map_err(|error| SalienceError::Json(error.to_string()))
    }

    /// Pretty JSON `{"behaviour": "salience", "weights": [...]}`.
    pub fn to_json(&self) -> String {
        // Serialising finite numbers and a string cannot fail.
        serde_json::to_string_pretty(self).unwrap_or_default()
    }
}

/// How raw saliences are mapped before they enter the basal ganglia (\[choice\], see the module
/// docs). [`SalienceInput::DEFAULT`] is `Scale(0.4)`.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum SalienceInput {
    /// Unchanged.
    Raw,
    /// Multiplied by the factor.
    Scale(f64),
    /// Clamped to `[lower, upper]`.
    Clip { lower: f64, upper: f64 },
    /// `limit · tanh(c / limit)`: slope 1 near 0, bounded by ±limit.
    Tanh { limit: f64 },
}

impl Default for SalienceInput {
    fn default() -> SalienceInput {
        SalienceInput::DEFAULT
    }
}

impl SalienceInput {
    /// The default mapping: linear scaling by 0.4.
    pub const DEFAULT: SalienceInput = SalienceInput::Scale(0.4);

    /// Maps one raw salience.
    pub fn apply(self, raw: f64) -> f64 {
        match self {
            SalienceInput::Raw => raw,
            SalienceInput::Scale(factor) => factor * raw,
            SalienceInput::Clip { lower, upper } => raw.max(lower).min(upper),
            SalienceInput::Tanh { limit } => limit * (raw / limit).tanh(),
        }
    }

    /// Maps every raw salience.
    pub fn apply_all<const N: usize>(self, raw: &[f64; N]) -> [f64; N] {
        raw.map(|c| self.apply(c))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::basal_ganglia::{BasalGanglia, GprParameters, resting_gpi};
    use crate::selection::ActionSelector;

    const DT: f64 = 1.0 / 150.0;

    #[test]
    fn channels_are_in_the_conventional_order_with_names() {
        let names: Vec<&str> = Channel::ALL.iter().map(|c| c.name()).collect();
        assert_eq!(
            names,
            [
                "cylinder-seek",
                "cylinder-pickup",
                "wall-seek",
                "corner-seek",
                "cylinder-deposit"
            ]
        );
        for (index, channel) in Channel::ALL.into_iter().enumerate() {
            assert_eq!(channel.index(), index);
            assert_eq!(Channel::from_index(index), Some(channel));
            assert_eq!(Channel::from_name(channel.name()), Some(channel));
        }
        assert_eq!(Channel::from_index(5), None);
        assert_eq!(Channel::from_name("none"), None);
    }

    #[test]
    fn genome_round_trips_row_major() {
        let weights = SalienceWeights::hand_picked();
        let genome = weights.to_genome();
        assert_eq!(genome[3 * 5], 1.9); // corner-seek persistence
        assert_eq!(genome[4 * 5 + 2], 0.75); // cylinder-deposit gripper-status
        assert_eq!(genome[5 + 1], 0.1); // cylinder-pickup busy
        assert_eq!(SalienceWeights::from_genome(&genome), Ok(weights));
        assert_eq!(
            SalienceWeights::from_genome(&genome[..24]),
            Err(SalienceError::WrongLength(24))
        );
        let mut bad = genome;
        bad[6] = f64::INFINITY;
        assert!(matches!(
            SalienceWeights::from_genome(&bad),
            Err(SalienceError::NotFinite { index: 6, .. })
        ));
    }

    #[test]
    fn json_round_trips_and_reads_genome_files() {
        let weights = SalienceWeights::hand_picked();
        assert_eq!(SalienceWeights::from_json(&weights.to_json()), Ok(weights));
        let genome: Vec<String> = (0..25).map(|i| format!("{}.5", i)).collect();
        let file = format!(
            r#"{{"format":"evolve-genome/1","behaviour":"salience","weights":[{}],"fitness":3.5}}"#,
            genome.join(",")
        );
        let parsed = SalienceWeights::from_json(&file).unwrap();
        assert_eq!(parsed.row(Channel::CylinderPickup)[2], 7.5);
        let bare = format!(r#"{{"weights":[{}]}}"#, genome.join(","));
        assert_eq!(SalienceWeights::from_json(&bare), Ok(parsed));
        let wrong = format!(
            r#"{{"behaviour":"wall-seek","weights":[{}]}}"#,
            genome.join(",")
        );
        assert!(SalienceWeights::from_json(&wrong).is_err());
        assert!(SalienceWeights::from_json(r#"{"weights":[1.0]}"#).is_err());
        assert!(SalienceWeights::from_json("not json").is_err());
    }

    #[test]
    fn salience_is_the_dot_product_with_the_wired_signals() {
        let signals = SalienceSignals {
            wall_detect: 1.0,
            cylinder_detect: -1.0,
            corner_detect: -1.0,
            gripper_status: 1.0,
            fear: 0.25,
            hunger: 0.5,
        };
        let persistence = [0.0, 0.0, 0.0, 1.0, 0.0];
        let busy = [0.0, 0.0, 0.0, 0.0, 0.0];
        let inputs = channel_inputs(&signals, &persistence, &busy);
        let s = SalienceWeights::hand_picked().saliences(&inputs);
        // wall-detect +1, cylinder-detect −1, corner-detect −1, gripper-status +1.
        let expected = [
            -0.3 + 0.3 + 0.9 * 0.5,
            -0.3 - 0.3 + 0.9 * 0.5,
            -0.3 + 0.3 + 0.9 * 0.25,
            1.9 + 0.3 + 0.3 + 0.8 * 0.25,
            0.75 - 0.75 + 0.5 * 0.5,
        ];
        for (a, e) in s.iter().zip(expected) {
            assert!((a - e).abs() < 1e-12, "{s:?} vs {expected:?}");
        }
    }

    #[test]
    fn persistence_follows_the_gpi_relative_to_rest() {
        let rest = 0.1686;
        assert_eq!(persistence(0.0, rest), 1.0);
        assert_eq!(persistence(rest, rest), 0.0);
        assert_eq!(persistence(0.5, rest), 0.0);
        assert!((persistence(rest / 4.0, rest) - 0.75).abs() < 1e-12);
        assert_eq!(persistence(0.0, 0.0), 0.0);
        assert_eq!(persistence(f64::NAN, rest), 0.0);
    }

    #[test]
    fn mappings_apply_as_documented() {
        assert_eq!(SalienceInput::default(), SalienceInput::Scale(0.4));
        assert_eq!(SalienceInput::Raw.apply(2.5), 2.5);
        assert!((SalienceInput::DEFAULT.apply(2.5) - 1.0).abs() < 1e-12);
        assert_eq!(
            SalienceInput::Clip {
                lower: -1.0,
                upper: 1.0
            }
            .apply(2.5),
            1.0
        );
        assert_eq!(
            SalienceInput::Clip {
                lower: -1.0,
                upper: 1.0
            }
            .apply(-3.0),
            -1.0
        );
        let tanh = SalienceInput::Tanh { limit: 1.1 };
        assert!(tanh.apply(10.0) < 1.1 && (tanh.apply(0.01) - 0.01).abs() < 1e-6);
    }

    /// Runs the closed loop (salience → model → persistence → salience) for `steps` steps with
    /// fixed signals and returns the selection at every step and the final GPi.
    fn closed_loop(
        signals: &SalienceSignals,
        busy: &[f64; 5],
        mapping: SalienceInput,
        initially_selected: Option<Channel>,
        steps: usize,
    ) -> (Vec<Option<usize>>, Vec<f64>) {
        let parameters = GprParameters::default();
        let rest = resting_gpi(5, &parameters, DT);
        let weights = SalienceWeights::hand_picked();
        let mut model = BasalGanglia::new(5, parameters);
        let mut selector = ActionSelector::default();
        // Give the incumbent its full persistence for a second first, as if it had been
        // selected for a while.
        if let Some(incumbent) = initially_selected {
            let mut persistence = [0.0; 5];
            persistence[incumbent.index()] = 1.0;
            let raw = weights.saliences(&channel_inputs(signals, &persistence, busy));
            for _ in 0..150 {
                model.step(&mapping.apply_all(&raw), DT);
                selector.select(model.gpi());
            }
        }
        let mut selections = Vec::with_capacity(steps);
        for _ in 0..steps {
            let gpi = model.gpi();
            let persistence: [f64; 5] = std::array::from_fn(|k| super::persistence(gpi[k], rest));
            let raw = weights.saliences(&channel_inputs(signals, &persistence, busy));
            model.step(&mapping.apply_all(&raw), DT);
            selections.push(selector.select(model.gpi()));
        }
        (selections, model.gpi().to_vec())
    }

    fn holding_in_a_corner() -> SalienceSignals {
        SalienceSignals {
            wall_detect: 1.0,
            cylinder_detect: -1.0,
            corner_detect: 1.0,
            gripper_status: 1.0,
            fear: 0.2,
            hunger: 0.8,
        }
    }

    #[test]
    fn raw_hand_picked_saliences_saturate_the_model_and_the_default_mapping_selects() {
        // Holding a cylinder in a corner while depositing: raw saliences reach 3.6 for the
        // deposit channel (persistence 1.5 + busy 0.1 + 0.75 + 0.75 + 0.5·0.8) and 2.5 for
        // corner-seek.
        let signals = holding_in_a_corner();
        let busy = [0.0, 0.0, 0.0, 0.0, 1.0];
        let deposit = Channel::CylinderDeposit;
        let (raw, raw_gpi) = closed_loop(&signals, &busy, SalienceInput::Raw, Some(deposit), 600);
        assert!(raw[300..].iter().all(Option::is_none), "raw: {raw_gpi:?}");

        let (scaled, gpi) =
            closed_loop(&signals, &busy, SalienceInput::DEFAULT, Some(deposit), 600);
        assert!(
            scaled.iter().all(|&s| s == Some(deposit.index())),
            "{gpi:?}"
        );
        assert!(gpi[deposit.index()] < 0.05, "{gpi:?}");
        assert!(
            gpi.iter()
                .enumerate()
                .all(|(k, &y)| k == deposit.index() || y > 0.2)
        );
    }

    #[test]
    fn under_the_default_mapping_a_fresh_bid_wins_from_rest_and_persists() {
        // Start of a run: high fear, little hunger, nothing perceived. Wall-seek bids 0.9 raw
        // (0.36 scaled), cylinder-seek 0.69; nothing has persistence yet.
        let signals = SalienceSignals {
            wall_detect: -1.0,
            cylinder_detect: -1.0,
            corner_detect: -1.0,
            gripper_status: -1.0,
            fear: 1.0,
            hunger: 0.1,
        };
        let (selections, gpi) = closed_loop(&signals, &[0.0; 5], SalienceInput::DEFAULT, None, 600);
        let wall_seek = Some(Channel::WallSeek.index());
        let first = selections.iter().position(|&s| s == wall_seek);
        assert!(first.is_some_and(|t| t < 75), "{first:?} {gpi:?}");
        assert!(
            selections[first.unwrap_or(0)..]
                .iter()
                .all(|&s| s == wall_seek),
            "{gpi:?}"
        );
        // Raw, the same bids run into saturation as persistence adds up and nothing is selected
        // for good.
        let (raw, _) = closed_loop(&signals, &[0.0; 5], SalienceInput::Raw, None, 600);
        assert!(raw[300..].iter().all(Option::is_none));
    }
}
