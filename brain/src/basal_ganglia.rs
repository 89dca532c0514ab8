//! The Gurney–Prescott–Redgrave (2001) basal ganglia model that selects among the behaviours.
//!
//! This module is the selection circuit only: it turns one salience per channel into the
//! inhibitory output of the globus pallidus internal segment (GPi), near 0 for a disinhibited
//! (selected) channel and high for a suppressed one. It does not compute saliences (see
//! [`crate::salience`]) nor decide which channel wins (see [`crate::selection`]).
//!
//! # The model (SPEC §8)
//!
//! Every nucleus of every channel is a leaky integrator with activation `a`, time constant
//! τ = 40 ms and piecewise-linear output `y = clamp(a − ε, 0, 1)`. With `c_i` the salience of
//! channel `i` and `Σ_j` summing over every channel (including `i`):
//!
//! ```text
//! u_D1_i  = (1 + λ) · c_i                                    ε = 0.2
//! u_D2_i  = (1 − λ) · c_i                                    ε = 0.2
//! u_STN_i = c_i − y_GPe_i                                    ε = −0.25
//! u_GPe_i = 0.9 · Σ_j y_STN_j − y_D2_i                       ε = −0.2
//! u_GPi_i = 0.9 · Σ_j y_STN_j − 0.3 · y_GPe_i − y_D1_i       ε = −0.2
//! ```
//!
//! λ is the dopamine level (0.2 by default, "normal selection"). Every weight and threshold is a
//! named field of [`GprParameters`], whose [`Default`] is the published model.
//!
//! The update is synchronous: every nucleus reads the outputs of the previous step, then all
//! activations advance together with the exact zero-order-hold solution of `τ·da/dt = u − a`
//! over one step, `a ← u + (a − u)·exp(−dt/τ)`. Activations start at 0.
//!
//! # The thalamo-cortical variant
//!
//! [`LoopVariant::ThalamoCortical`] adds, per channel, the cortex–thalamus loop of the Prescott et
//! al. (2006) robot model (SPEC §8, optional variant): a cortical unit `u_Ctx = c_i + y_VL_i`
//! whose output, mixed half and half with the salience (`0.5·c_i + 0.5·y_Ctx_i`), replaces `c_i`
//! as the input of the striatum (D1, D2) and STN; a thalamic unit
//! `u_VL = y_Ctx_i − y_GPi_i − 0.125·y_TRN_i − 0.4·Σ_{j≠i} y_TRN_j`; and a reticular unit
//! `u_TRN = y_Ctx_i + y_VL_i − 0.2·y_GPi_i`; ε = 0 for all three. The weights are the fields of
//! [`ThalamoCorticalParameters`].

use serde::{Deserialize, Serialize};

/// Which circuit to run.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum LoopVariant {
    /// The GPR intrinsic model alone (the default).
    #[default]
    Intrinsic,
    /// The intrinsic model inside the thalamo-cortical loop (cortex, VL thalamus, TRN).
    ThalamoCortical,
}

/// Weights and thresholds of the thalamo-cortical loop ([`LoopVariant::ThalamoCortical`]).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct ThalamoCorticalParameters {
    /// Weight of the salience in the cortical input (1).
    pub salience_to_cortex: f64,
    /// Weight of the VL thalamus output in the cortical input (1).
    pub thalamus_to_cortex: f64,
    /// Share of the salience in the striatal and STN input (0.5); the rest is cortex.
    pub salience_share: f64,
    /// Share of the cortex output in the striatal and STN input (0.5).
    pub cortex_share: f64,
    /// Weight of cortex → VL thalamus (1).
    pub cortex_to_thalamus: f64,
    /// Weight of GPi → VL thalamus (inhibitory, 1).
    pub gpi_to_thalamus: f64,
    /// Weight of the channel's own TRN → VL thalamus (inhibitory, 0.125).
    pub trn_to_thalamus_within: f64,
    /// Weight of every other channel's TRN → VL thalamus (inhibitory, 0.4).
    pub trn_to_thalamus_between: f64,
    /// Weight of cortex → TRN (1).
    pub cortex_to_trn: f64,
    /// Weight of VL thalamus → TRN (1).
    pub thalamus_to_trn: f64,
    /// Weight of GPi → TRN (inhibitory, 0.2).
    pub gpi_to_trn: f64,
    /// Output threshold ε of the cortex (0).
    pub cortex_threshold: f64,
    /// Output threshold ε of the VL thalamus (0).
    pub thalamus_threshold: f64,
    /// Output threshold ε of the TRN (0).
    pub trn_threshold: f64,
}

impl Default for ThalamoCorticalParameters {
    fn default() -> ThalamoCorticalParameters {
        ThalamoCorticalParameters {
            salience_to_cortex: 1.0,
            thalamus_to_cortex: 1.0,
            salience_share: 0.5,
            cortex_share: 0.5,
            cortex_to_thalamus: 1.0,
            gpi_to_thalamus: 1.0,
            trn_to_thalamus_within: 0.125,
            trn_to_thalamus_between: 0.4,
            cortex_to_trn: 1.0,
            thalamus_to_trn: 1.0,
            gpi_to_trn: 0.2,
            cortex_threshold: 0.0,
            thalamus_threshold: 0.0,
            trn_threshold: 0.0,
        }
    }
}

/// Every parameter of the model; [`Default`] is the published GPR model (SPEC §8).
///
/// Inhibitory connections are given as positive weights and subtracted.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct GprParameters {
    /// Dopamine level λ (0.2): D1 gain `1 + λ`, D2 gain `1 − λ`.
    pub dopamine: f64,
    /// Time constant τ of every leaky integrator, in seconds (0.04).
    pub time_constant: f64,
    /// Output threshold ε of the D1 striatum (0.2).
    pub d1_threshold: f64,
    /// Output threshold ε of the D2 striatum (0.2).
    pub d2_threshold: f64,
    /// Output threshold ε of the STN (−0.25).
    pub stn_threshold: f64,
    /// Output threshold ε of the GPe (−0.2).
    pub gpe_threshold: f64,
    /// Output threshold ε of the GPi (−0.2).
    pub gpi_threshold: f64,
    /// Weight of the salience into the STN (1).
    pub salience_to_stn: f64,
    /// Weight of GPe → STN, same channel (inhibitory, 1).
    pub gpe_to_stn: f64,
    /// Weight of the summed STN output → GPe (excitatory, diffuse, 0.9).
    pub stn_to_gpe: f64,
    /// Weight of D2 → GPe, same channel (inhibitory, 1).
    pub d2_to_gpe: f64,
    /// Weight of the summed STN output → GPi (excitatory, diffuse, 0.9).
    pub stn_to_gpi: f64,
    /// Weight of GPe → GPi, same channel (inhibitory, 0.3).
    pub gpe_to_gpi: f64,
    /// Weight of D1 → GPi, same channel (inhibitory, 1).
    pub d1_to_gpi: f64,
    /// Intrinsic model alone, or inside the thalamo-cortical loop.
    pub variant: LoopVariant,
    /// The loop's weights (used by [`LoopVariant::ThalamoCortical`] only).
    pub thalamo_cortical: ThalamoCorticalParameters,
}

impl Default for GprParameters {
    fn default() -> GprParameters {
        GprParameters {
            dopamine: 0.2,
            time_constant: 0.04,
            d1_threshold: 0.2,
            d2_threshold: 0.2,
            stn_threshold: -0.25,
            gpe_threshold: -0.2,
            gpi_threshold: -0.2,
            salience_to_stn: 1.0,
            gpe_to_stn: 1.0,
            stn_to_gpe: 0.9,
            d2_to_gpe: 1.0,
            stn_to_gpi: 0.9,
            gpe_to_gpi: 0.3,
            d1_to_gpi: 1.0,
            variant: LoopVariant::Intrinsic,
            thalamo_cortical: ThalamoCorticalParameters::default(),
        }
    }
}

impl GprParameters {
    /// The default parameters with dopamine level `dopamine`.
    pub fn with_dopamine(dopamine: f64) -> GprParameters {
        GprParameters {
            dopamine,
            ..GprParameters::default()
        }
    }

    /// The default parameters with the given loop variant.
    pub fn with_variant(variant: LoopVariant) -> GprParameters {
        GprParameters {
            variant,
            ..GprParameters::default()
        }
    }
}

/// The outputs `y` of every nucleus, one value per channel.
///
/// `ctx`, `vl` and `trn` are empty for [`LoopVariant::Intrinsic`].
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct NucleusOutputs {
    pub d1: Vec<f64>,
    pub d2: Vec<f64>,
    pub stn: Vec<f64>,
    pub gpe: Vec<f64>,
    pub gpi: Vec<f64>,
    pub ctx: Vec<f64>,
    pub vl: Vec<f64>,
    pub trn: Vec<f64>,
}

/// Activations of one nucleus type over all channels, with their outputs.
#[derive(Clone, Debug)]
struct Nucleus {
    activation: Vec<f64>,
    output: Vec<f64>,
    threshold: f64,
}

impl Nucleus {
    fn new(channels: usize, threshold: f64) -> Nucleus {
        let mut nucleus = Nucleus {
            activation: vec![0.0; channels],
            output: vec![0.0; channels],
            threshold,
        };
        nucleus.reset();
        nucleus
    }

    fn reset(&mut self) {
        self.activation.fill(0.0);
        let threshold = self.threshold;
        for y in &mut self.output {
            *y = piecewise_linear(0.0, threshold);
        }
    }

    /// Advances every activation towards its input by one zero-order-hold step
    /// (`decay = exp(−dt/τ)`) and refreshes the outputs.
    fn advance(&mut self, inputs: &[f64], decay: f64) {
        for ((a, y), &u) in self.activation.iter_mut().zip(&mut self.output).zip(inputs) {
            *a = u + (*a - u) * decay;
            *y = piecewise_linear(*a, self.threshold);
        }
    }
}

/// `clamp(a − ε, 0, 1)`.
fn piecewise_linear(activation: f64, threshold: f64) -> f64 {
    (activation - threshold).clamp(0.0, 1.0)
}

/// The basal ganglia of `channels` channels, stepped one control step at a time.
#[derive(Clone, Debug)]
pub struct BasalGanglia {
    parameters: GprParameters,
    d1: Nucleus,
    d2: Nucleus,
    stn: Nucleus,
    gpe: Nucleus,
    gpi: Nucleus,
    ctx: Nucleus,
    vl: Nucleus,
    trn: Nucleus,
    /// Scratch buffers for the inputs of one step (kept to avoid allocating per step).
    scratch: Scratch,
}

#[derive(Clone, Debug, Default)]
struct Scratch {
    striatal_input: Vec<f64>,
    d1: Vec<f64>,
    d2: Vec<f64>,
    stn: Vec<f64>,
    gpe: Vec<f64>,
    gpi: Vec<f64>,
    ctx: Vec<f64>,
    vl: Vec<f64>,
    trn: Vec<f64>,
}

impl BasalGanglia {
    /// A model of `channels` channels at rest (every activation 0).
    pub fn new(channels: usize, parameters: GprParameters) -> BasalGanglia {
        let loop_channels = match parameters.variant {
            LoopVariant::Intrinsic => 0,
            LoopVariant::ThalamoCortical => channels,
        };
        let tc = &parameters.thalamo_cortical;
        let buffer = |n: usize| vec![0.0; n];
        BasalGanglia {
            d1: Nucleus::new(channels, parameters.d1_threshold),
            d2: Nucleus::new(channels, parameters.d2_threshold),
            stn: Nucleus::new(channels, parameters.stn_threshold),
            gpe: Nucleus::new(channels, parameters.gpe_threshold),
            gpi: Nucleus::new(channels, parameters.gpi_threshold),
            ctx: Nucleus::new(loop_channels, tc.cortex_threshold),
            vl: Nucleus::new(loop_channels, tc.thalamus_threshold),
            trn: Nucleus::new(loop_channels, tc.trn_threshold),
            scratch: Scratch {
                striatal_input: buffer(channels),
                d1: buffer(channels),
                d2: buffer(channels),
                stn: buffer(channels),
                gpe: buffer(channels),
                gpi: buffer(channels),
                ctx: buffer(loop_channels),
                vl: buffer(loop_channels),
                trn: buffer(loop_channels),
            },
            parameters,
        }
    }

    /// Number of channels.
    pub fn channels(&self) -> usize {
        self.gpi.output.len()
    }

    /// The parameters the model runs with.
    pub fn parameters(&self) -> &GprParameters {
        &self.parameters
    }

    /// One synchronous update over `dt` seconds with the given saliences (one per channel).
    ///
    /// Every nucleus reads the previous step's outputs. A missing salience counts as 0 and extra
    /// ones are ignored, so a caller's length mistake degrades instead of panicking; callers
    /// should pass exactly [`BasalGanglia::channels`] values.
    pub fn step(&mut self, saliences: &[f64], dt: f64) {
        let n = self.channels();
        let p = self.parameters;
        let tc = p.thalamo_cortical;
        let salience = |i: usize| saliences.get(i).copied().unwrap_or(0.0);
        let decay = (-dt / p.time_constant).exp();
        let s = &mut self.scratch;

        // What the striatum and STN see: the salience, or the salience mixed with the cortex.
        for i in 0..n {
            s.striatal_input[i] = match p.variant {
                LoopVariant::Intrinsic => salience(i),
                LoopVariant::ThalamoCortical => {
                    tc.salience_share * salience(i) + tc.cortex_share * self.ctx.output[i]
                }
            };
        }

        let stn_total: f64 = self.stn.output.iter().sum();
        for i in 0..n {
            let c = s.striatal_input[i];
            s.d1[i] = (1.0 + p.dopamine) * c;
            s.d2[i] = (1.0 - p.dopamine) * c;
            s.stn[i] = p.salience_to_stn * c - p.gpe_to_stn * self.gpe.output[i];
            s.gpe[i] = p.stn_to_gpe * stn_total - p.d2_to_gpe * self.d2.output[i];
            s.gpi[i] = p.stn_to_gpi * stn_total
                - p.gpe_to_gpi * self.gpe.output[i]
                - p.d1_to_gpi * self.d1.output[i];
        }

        if p.variant == LoopVariant::ThalamoCortical {
            let trn_total: f64 = self.trn.output.iter().sum();
            for i in 0..n {
                let ctx = self.ctx.output[i];
                let vl = self.vl.output[i];
                let trn = self.trn.output[i];
                let gpi = self.gpi.output[i];
                s.ctx[i] = tc.salience_to_cortex * salience(i) + tc.thalamus_to_cortex * vl;
                s.vl[i] = tc.cortex_to_thalamus * ctx
                    - tc.gpi_to_thalamus * gpi
                    - tc.trn_to_thalamus_within * trn
                    - tc.trn_to_thalamus_between * (trn_total - trn);
                s.trn[i] = tc.cortex_to_trn * ctx + tc.thalamus_to_trn * vl - tc.gpi_to_trn * gpi;
            }
            self.ctx.advance(&s.ctx, decay);
            self.vl.advance(&s.vl, decay);
            self.trn.advance(&s.trn, decay);
        }

        self.d1.advance(&s.d1, decay);
        self.d2.advance(&s.d2, decay);
        self.stn.advance(&s.stn, decay);
        self.gpe.advance(&s.gpe, decay);
        self.gpi.advance(&s.gpi, decay);
    }

    /// The GPi output `y_GPi` of every channel: near 0 = disinhibited (selected).
    pub fn gpi(&self) -> &[f64] {
        &self.gpi.output
    }

    /// The outputs of every nucleus (a copy).
    pub fn outputs(&self) -> NucleusOutputs {
        NucleusOutputs {
            d1: self.d1.output.clone(),
            d2: self.d2.output.clone(),
            stn: self.stn.output.clone(),
            gpe: self.gpe.output.clone(),
            gpi: self.gpi.output.clone(),
            ctx: self.ctx.output.clone(),
            vl: self.vl.output.clone(),
            trn: self.trn.output.clone(),
        }
    }

    /// Back to rest: every activation 0.
    pub fn reset(&mut self) {
        for nucleus in [
            &mut self.d1,
            &mut self.d2,
            &mut self.stn,
            &mut self.gpe,
            &mut self.gpi,
            &mut self.ctx,
            &mut self.vl,
            &mut self.trn,
        ] {
            nucleus.reset();
        }
    }
}

/// Number of steps [`resting_gpi`] runs; at dt = 1/150 s that is 40 s, hundreds of τ.
pub const SETTLING_STEPS: usize = 6000;

/// `y_rest`: the GPi output of every channel with all saliences 0, after settling from rest
/// ([`SETTLING_STEPS`] steps of `dt`). About 0.1686 for five channels with the defaults.
///
/// Every channel has the same value by symmetry; returns channel 0's (0 for no channels).
pub fn resting_gpi(channels: usize, parameters: &GprParameters, dt: f64) -> f64 {
    let mut model = BasalGanglia::new(channels, *parameters);
    let zeros = vec![0.0; channels];
    for _ in 0..SETTLING_STEPS {
        model.step(&zeros, dt);
    }
    model.gpi().first().copied().unwrap_or(0.0)
}

#[cfg(test)]
mod tests {
    use super::*;

    const DT: f64 = 1.0 / 150.0;
    const TOLERANCE: f64 = 0.0005;

    fn run(saliences: &[f64], parameters: GprParameters, steps: usize) -> BasalGanglia {
        let mut model = BasalGanglia::new(saliences.len(), parameters);
        for _ in 0..steps {
            model.step(saliences, DT);
        }
        model
    }

    fn assert_close(actual: &[f64], expected: &[f64]) {
        assert_eq!(actual.len(), expected.len());
        for (i, (a, e)) in actual.iter().zip(expected).enumerate() {
            assert!(
                (a - e).abs() <= TOLERANCE,
                "channel {i}: {a} vs {e} (all: {actual:?})"
            );
        }
    }

    #[test]
    fn all_zero_saliences_settle_at_the_resting_output() {
        let model = run(&[0.0; 5], GprParameters::default(), 600);
        assert_close(model.gpi(), &[0.1686; 5]);
        let rest = resting_gpi(5, &GprParameters::default(), DT);
        assert!((rest - 0.1686).abs() <= TOLERANCE, "{rest}");
    }

    #[test]
    fn two_active_channels_select_the_stronger() {
        let model = run(&[0.4, 0.6, 0.0, 0.0, 0.0], GprParameters::default(), 600);
        assert_close(model.gpi(), &[0.2335, 0.0415, 0.4775, 0.4775, 0.4775]);
    }

    #[test]
    fn a_strong_channel_among_mixed_saliences_is_fully_disinhibited() {
        let model = run(&[0.6, 0.0, 0.9, 0.2, -1.5], GprParameters::default(), 600);
        let gpi = model.gpi();
        assert_eq!(gpi[2], 0.0, "{gpi:?}");
        assert!(
            gpi.iter().enumerate().all(|(i, &y)| i == 2 || y > 0.1),
            "{gpi:?}"
        );
    }

    #[test]
    fn the_first_step_from_rest_is_the_zero_order_hold_step() {
        // From a = 0 with c_0 = 1: u_D1 = 1.2, u_D2 = 0.8, u_STN = 1, and u_GPe, u_GPi read the
        // initial outputs y_STN = 0.25 per channel, y_GPe = y_GPi = 0.2, y_D = 0.
        let mut model = BasalGanglia::new(2, GprParameters::default());
        model.step(&[1.0, 0.0], DT);
        let k = 1.0 - (-DT / 0.04_f64).exp();
        let out = model.outputs();
        assert!((out.d1[0] - (1.2 * k - 0.2).max(0.0)).abs() < 1e-12);
        assert!((out.stn[0] - ((1.0 - 0.2) * k + 0.25)).abs() < 1e-12);
        assert!((out.stn[1] - ((-0.2) * k + 0.25)).abs() < 1e-12);
        assert!((out.gpe[0] - (0.9 * 0.5 * k + 0.2)).abs() < 1e-12);
        assert!((out.gpi[0] - ((0.9 * 0.5 - 0.3 * 0.2) * k + 0.2)).abs() < 1e-12);
        assert!(out.ctx.is_empty() && out.vl.is_empty() && out.trn.is_empty());
    }

    #[test]
    fn several_saturating_saliences_select_nothing() {
        let model = run(&[1.8, 1.9, 1.6, 0.0, 0.0], GprParameters::default(), 600);
        let gpi = model.gpi();
        assert!(gpi.iter().all(|&y| y > 0.1), "{gpi:?}");
        // The same ranking within the model's range selects the strongest.
        let model = run(&[0.5, 0.9, 0.3, 0.0, 0.0], GprParameters::default(), 600);
        let gpi = model.gpi();
        assert!(gpi[1] < 0.025 && gpi.iter().enumerate().all(|(i, &y)| i == 1 || y > 0.1));
    }

    #[test]
    fn dopamine_changes_selection() {
        let saliences = [0.4, 0.6, 0.0, 0.0, 0.0];
        let low = run(&saliences, GprParameters::with_dopamine(0.0), 600);
        let normal = run(&saliences, GprParameters::default(), 600);
        let high = run(&saliences, GprParameters::with_dopamine(0.6), 600);
        // Less dopamine: the winner is less disinhibited; more: the loser is released too.
        assert!(low.gpi()[1] > 0.1, "{:?}", low.gpi());
        assert!(normal.gpi()[1] < 0.05 && normal.gpi()[0] > 0.2);
        assert!(
            high.gpi()[0] < 0.025 && high.gpi()[1] < 0.025,
            "{:?}",
            high.gpi()
        );
    }

    #[test]
    fn any_number_of_channels_is_supported() {
        for channels in [1, 2, 3, 8, 12] {
            let mut saliences = vec![0.0; channels];
            saliences[channels - 1] = 0.7;
            let model = run(&saliences, GprParameters::default(), 600);
            let gpi = model.gpi();
            assert_eq!(gpi.len(), channels);
            assert!(gpi[channels - 1] < 0.025, "{channels}: {gpi:?}");
            assert!(
                gpi[..channels - 1].iter().all(|&y| y > 0.1),
                "{channels}: {gpi:?}"
            );
        }
        assert_eq!(
            BasalGanglia::new(0, GprParameters::default()).gpi(),
            &[] as &[f64]
        );
    }

    #[test]
    fn reset_returns_to_rest() {
        let fresh = BasalGanglia::new(3, GprParameters::default());
        let mut model = run(&[0.5, 0.1, 0.9], GprParameters::default(), 50);
        model.reset();
        assert_eq!(model.outputs(), fresh.outputs());
    }

    #[test]
    fn the_thalamo_cortical_loop_selects_more_crisply() {
        let parameters = GprParameters::with_variant(LoopVariant::ThalamoCortical);
        let looped = run(&[0.4, 0.6, 0.0, 0.0, 0.0], parameters, 600);
        let plain = run(&[0.4, 0.6, 0.0, 0.0, 0.0], GprParameters::default(), 600);
        let gpi = looped.gpi();
        assert!(gpi[1] < plain.gpi()[1], "{gpi:?}");
        assert!(gpi[1] < 0.01, "{gpi:?}");
        assert!(gpi[0] > 0.1, "{gpi:?}");
        let outputs = looped.outputs();
        assert_eq!(outputs.ctx.len(), 5);
        assert!(outputs.vl[1] > outputs.vl[0]);
    }
}
