//! `evolve-cli bg`: the basal ganglia model alone on fixed saliences, and the two-channel
//! selection map (`bg sweep`).
//!
//! The model is `brain::basal_ganglia`; this module only parses the flags, runs it and prints or
//! draws what it computed. "Selected" here means the channel's GPi output is below the threshold
//! after the last step (no hysteresis, since the saliences are fixed).

use std::path::PathBuf;

use anyhow::{Context, bail};
use brain::basal_ganglia::{BasalGanglia, GprParameters, LoopVariant, NucleusOutputs};
use clap::{Args, Subcommand, ValueEnum};
use serde::Serialize;

use crate::plot::{self, SelectionMap, SelectionOutcome};

/// Default selection threshold on the GPi output: the "on" level of the authors' Simulink model
/// (SPEC §8).
pub const DEFAULT_THRESHOLD: f64 = 0.025;

/// Flags of `bg`.
#[derive(Debug, Args)]
#[command(subcommand_negates_reqs = true, args_conflicts_with_subcommands = true)]
pub struct BgArgs {
    #[command(subcommand)]
    pub action: Option<BgAction>,
    #[command(flatten)]
    pub run: BgRunArgs,
}

/// `bg` sub-actions.
#[derive(Debug, Subcommand)]
pub enum BgAction {
    /// Draw the two-channel selection map (saliences of channels 1 and 2 from 0 to 1).
    Sweep(SweepArgs),
}

/// The model's settings, shared by `bg` and `bg sweep`.
#[derive(Debug, Args, Clone)]
pub struct ModelArgs {
    /// Control steps to run from rest.
    #[arg(long, default_value_t = 600)]
    pub steps: usize,
    /// Step length in seconds.
    #[arg(long, default_value_t = 1.0 / 150.0)]
    pub dt: f64,
    /// Dopamine level λ.
    #[arg(long, default_value_t = 0.2)]
    pub dopamine: f64,
    /// The circuit: the intrinsic GPR model or with the thalamo-cortical loop.
    #[arg(long, value_enum, default_value_t = VariantArg::Intrinsic)]
    pub variant: VariantArg,
    /// A channel counts as selected when its GPi output is below this.
    #[arg(long, default_value_t = DEFAULT_THRESHOLD)]
    pub threshold: f64,
}

/// Flags of `bg` without a sub-action.
#[derive(Debug, Args)]
pub struct BgRunArgs {
    /// One salience per channel, comma-separated (e.g. 0.4,0.6,0,0,0 or -0.3,0.5,0,0,0).
    #[arg(
        long,
        value_delimiter = ',',
        required = true,
        allow_hyphen_values = true
    )]
    pub saliences: Vec<f64>,
    #[command(flatten)]
    pub model: ModelArgs,
    /// Print JSON instead of text.
    #[arg(long)]
    pub json: bool,
    /// Also print every nucleus' output at every step.
    #[arg(long)]
    pub trace: bool,
}

/// Flags of `bg sweep`.
#[derive(Debug, Args)]
pub struct SweepArgs {
    /// The PNG file to write.
    #[arg(long)]
    pub out: PathBuf,
    /// Number of channels of the model (channels beyond 2 get salience 0).
    #[arg(long, default_value_t = 5)]
    pub channels: usize,
    /// Salience values per axis, evenly from 0 to 1.
    #[arg(long, default_value_t = 21)]
    pub points: usize,
    #[command(flatten)]
    pub model: ModelArgs,
}

/// `--variant` values.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum VariantArg {
    Intrinsic,
    ThalamoCortical,
}

impl ModelArgs {
    fn parameters(&self) -> anyhow::Result<GprParameters> {
        if !(self.dt.is_finite() && self.dt > 0.0) {
            bail!("--dt must be a positive number of seconds, got {}", self.dt);
        }
        if !self.dopamine.is_finite() {
            bail!("--dopamine must be a finite number, got {}", self.dopamine);
        }
        let variant = match self.variant {
            VariantArg::Intrinsic => LoopVariant::Intrinsic,
            VariantArg::ThalamoCortical => LoopVariant::ThalamoCortical,
        };
        Ok(GprParameters {
            dopamine: self.dopamine,
            variant,
            ..GprParameters::default()
        })
    }
}

/// One step of the trace.
#[derive(Debug, Serialize)]
struct TraceRow {
    step: usize,
    time: f64,
    outputs: NucleusOutputs,
}

/// What `bg` reports.
#[derive(Debug, Serialize)]
struct BgReport {
    steps: usize,
    dt: f64,
    dopamine: f64,
    variant: &'static str,
    threshold: f64,
    saliences: Vec<f64>,
    outputs: NucleusOutputs,
    /// Channels (0-based) whose GPi output is below the threshold.
    selected: Vec<usize>,
    #[serde(skip_serializing_if = "Option::is_none")]
    trace: Option<Vec<TraceRow>>,
}

/// Runs the model from rest on fixed saliences; returns the last outputs and, when asked, every
/// step's outputs.
pub fn run_fixed(
    saliences: &[f64],
    parameters: GprParameters,
    steps: usize,
    dt: f64,
    keep_trace: bool,
) -> (NucleusOutputs, Vec<NucleusOutputs>) {
    let mut model = BasalGanglia::new(saliences.len(), parameters);
    let mut trace = Vec::new();
    for _ in 0..steps {
        model.step(saliences, dt);
        if keep_trace {
            trace.push(model.outputs());
        }
    }
    (model.outputs(), trace)
}

fn selected(gpi: &[f64], threshold: f64) -> Vec<usize> {
    (0..gpi.len()).filter(|&i| gpi[i] < threshold).collect()
}

fn variant_name(variant: VariantArg) -> &'static str {
    match variant {
        VariantArg::Intrinsic => "intrinsic",
        VariantArg::ThalamoCortical => "thalamo-cortical",
    }
}

/// The nuclei of an output set with their names, skipping the loop's when empty.
fn nuclei(outputs: &NucleusOutputs) -> Vec<(&'static str, &[f64])> {
    [
        ("D1", &outputs.d1),
        ("D2", &outputs.d2),
        ("STN", &outputs.stn),
        ("GPe", &outputs.gpe),
        ("GPi", &outputs.gpi),
        ("Ctx", &outputs.ctx),
        ("VL", &outputs.vl),
        ("TRN", &outputs.trn),
    ]
    .into_iter()
    .filter(|(_, values)| !values.is_empty())
    .map(|(name, values)| (name, values.as_slice()))
    .collect()
}

/// Entry point of `bg`.
pub fn run(args: BgArgs) -> anyhow::Result<()> {
    match args.action {
        Some(BgAction::Sweep(sweep)) => run_sweep(sweep),
        None => run_once(args.run),
    }
}

fn run_once(args: BgRunArgs) -> anyhow::Result<()> {
    if args.saliences.is_empty() {
        bail!("--saliences needs at least one value");
    }
    if let Some(bad) = args.saliences.iter().find(|s| !s.is_finite()) {
        bail!("--saliences must be finite numbers, got {bad}");
    }
    let model = &args.model;
    let parameters = model.parameters()?;
    let (outputs, trace) = run_fixed(
        &args.saliences,
        parameters,
        model.steps,
        model.dt,
        args.trace,
    );
    let report = BgReport {
        steps: model.steps,
        dt: model.dt,
        dopamine: model.dopamine,
        variant: variant_name(model.variant),
        threshold: model.threshold,
        saliences: args.saliences.clone(),
        selected: selected(&outputs.gpi, model.threshold),
        outputs,
        trace: args.trace.then(|| {
            trace
                .into_iter()
                .enumerate()
                .map(|(i, outputs)| TraceRow {
                    step: i + 1,
                    time: (i + 1) as f64 * model.dt,
                    outputs,
                })
                .collect()
        }),
    };
    if args.json {
        println!("{}", serde_json::to_string_pretty(&report)?);
        return Ok(());
    }
    print_text(&report)
}

fn print_text(report: &BgReport) -> anyhow::Result<()> {
    if let Some(trace) = &report.trace {
        let names = nuclei(&report.outputs);
        let mut header = vec!["step".to_owned(), "time_s".to_owned()];
        for (name, values) in &names {
            header.extend((1..=values.len()).map(|c| format!("{name}_{c}")));
        }
        let mut table = csv::Writer::from_writer(std::io::stdout().lock());
        table.write_record(&header)?;
        for row in trace {
            let mut fields = vec![row.step.to_string(), format!("{:.6}", row.time)];
            for (_, values) in nuclei(&row.outputs) {
                fields.extend(values.iter().map(|v| format!("{v:.6}")));
            }
            table.write_record(&fields)?;
        }
        table.flush()?;
        drop(table);
        println!();
    }
    println!(
        "basal ganglia ({} model, dopamine {}), {} steps of {:.6} s = {:.3} s from rest",
        report.variant,
        report.dopamine,
        report.steps,
        report.dt,
        report.steps as f64 * report.dt
    );
    let channels = report.saliences.len();
    let mut line = format!("{:<10}", "channel");
    for c in 1..=channels {
        line += &format!("{c:>10}");
    }
    println!("{line}");
    let mut line = format!("{:<10}", "salience");
    for s in &report.saliences {
        line += &format!("{s:>10.4}");
    }
    println!("{line}");
    for (name, values) in nuclei(&report.outputs) {
        let mut line = format!("{name:<10}");
        for v in values {
            line += &format!("{v:>10.4}");
        }
        println!("{line}");
    }
    if report.selected.is_empty() {
        println!("selected (GPi < {}): none", report.threshold);
    } else {
        let names: Vec<String> = report
            .selected
            .iter()
            .map(|c| (c + 1).to_string())
            .collect();
        println!(
            "selected (GPi < {}): channel {}",
            report.threshold,
            names.join(", ")
        );
    }
    Ok(())
}

/// Computes the selection map: the outcome for channel 1 salience `values[i]` and channel 2
/// salience `values[j]`, every other channel at 0.
pub fn selection_map(
    channels: usize,
    points: usize,
    parameters: GprParameters,
    steps: usize,
    dt: f64,
    threshold: f64,
) -> (Vec<f64>, Vec<Vec<SelectionOutcome>>) {
    let values: Vec<f64> = (0..points)
        .map(|k| {
            if points > 1 {
                k as f64 / (points - 1) as f64
            } else {
                0.0
            }
        })
        .collect();
    let outcomes = values
        .iter()
        .map(|&first| {
            values
                .iter()
                .map(|&second| {
                    let mut saliences = vec![0.0; channels];
                    saliences[0] = first;
                    saliences[1] = second;
                    let (outputs, _) = run_fixed(&saliences, parameters, steps, dt, false);
                    match (outputs.gpi[0] < threshold, outputs.gpi[1] < threshold) {
                        (true, true) => SelectionOutcome::Both,
                        (true, false) => SelectionOutcome::First,
                        (false, true) => SelectionOutcome::Second,
                        (false, false) => SelectionOutcome::Neither,
                    }
                })
                .collect()
        })
        .collect();
    (values, outcomes)
}

fn run_sweep(args: SweepArgs) -> anyhow::Result<()> {
    if args.channels < 2 {
        bail!("--channels must be at least 2 for a two-channel map");
    }
    if args.points < 2 {
        bail!("--points must be at least 2");
    }
    let model = &args.model;
    let parameters = model.parameters()?;
    let (values, outcomes) = selection_map(
        args.channels,
        args.points,
        parameters,
        model.steps,
        model.dt,
        model.threshold,
    );
    let count =
        |wanted: SelectionOutcome| outcomes.iter().flatten().filter(|&&o| o == wanted).count();
    let map = SelectionMap {
        title: format!(
            "Selection after {:.1} s, {} model, dopamine {}, GPi < {}",
            model.steps as f64 * model.dt,
            variant_name(model.variant),
            model.dopamine,
            model.threshold
        ),
        values,
        outcomes: outcomes.clone(),
    };
    plot::draw_selection_map(&args.out, &map)
        .with_context(|| format!("writing the selection map {}", args.out.display()))?;
    println!(
        "{} x {} salience pairs: channel 1 {}, channel 2 {}, both {}, none {}; wrote {}",
        args.points,
        args.points,
        count(SelectionOutcome::First),
        count(SelectionOutcome::Second),
        count(SelectionOutcome::Both),
        count(SelectionOutcome::Neither),
        args.out.display()
    );
    Ok(())
}
