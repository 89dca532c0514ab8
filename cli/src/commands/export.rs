//! `evolve-cli export`: every individual of every evolved generation of a run, in generation then
//! index order, as CSV or JSON lines, on standard output or in `--out` (written whole or not at
//! all). The individuals come from the server's `ExportRun` stream and are written as they
//! arrive: neither side holds the whole run.
//!
//! Columns (CSV) and keys (JSON): `generation`, `index`, `genome_id`, `fitness` (empty / null
//! until every trial is done), the trials' fitnesses in trial order (`trial_0` … in CSV, the
//! array `trials` in JSON; empty / null for a trial not yet done) and, with `--genomes`, the
//! weights (`weight_0` … / `weights`). Numbers are written in their shortest form that reads
//! back to the same `f64`.

use std::{
    io::{BufWriter, Write},
    path::{Path, PathBuf},
};

use anyhow::{Context, anyhow, bail};
use clap::{Args, ValueEnum};
use evo::{Behaviour, RunId};
use evolve_worker::connect::{ClientArgs, ClientConfig};
use proto::v1 as pb;
use serde::Serialize;

use crate::{
    remote::{call_error, client_config, export_run, runtime},
    wire::behaviour_from_proto,
};

/// The file format of an export.
#[derive(Clone, Copy, Debug, PartialEq, Eq, ValueEnum)]
pub enum ExportFormat {
    /// Comma-separated values with a header line.
    Csv,
    /// One JSON object per line.
    Jsonl,
}

/// Flags of `export`.
#[derive(Debug, Args)]
pub struct ExportArgs {
    #[command(flatten)]
    pub client: ClientArgs,
    /// The run to export.
    #[arg(long, value_name = "ID", value_parser = clap::value_parser!(i64).range(1..))]
    pub run: i64,
    /// The file format.
    #[arg(long)]
    pub format: ExportFormat,
    /// Also write each individual's weights.
    #[arg(long)]
    pub genomes: bool,
    /// Write the export to this file (default: standard output).
    #[arg(long, value_name = "FILE")]
    pub out: Option<PathBuf>,
}

/// Entry point of `export`.
pub fn run(args: ExportArgs) -> anyhow::Result<()> {
    let config = client_config(&args.client)?;
    let run_id = RunId(args.run);
    runtime()?.block_on(async {
        let (run, stream) = export_run(&config, run_id, args.genomes).await?;
        let export = Export::of(&run, args.format, args.genomes)?;
        match &args.out {
            None => {
                let stdout = BufWriter::new(std::io::stdout().lock());
                let (stdout, _) = export.write(&config, run_id, stream, stdout).await?;
                finish(stdout).context("cannot write the export to standard output")
            }
            Some(path) => {
                let file = temporary_file_beside(path)?;
                let (file, count) = export
                    .write(&config, run_id, stream, BufWriter::new(file))
                    .await?;
                let file = file
                    .into_inner()
                    .map_err(|error| error.into_error())
                    .and_then(|file| file.as_file().sync_data().map(|()| file))
                    .with_context(|| format!("cannot write {}", path.display()))?;
                file.persist(path)
                    .map_err(|error| error.error)
                    .with_context(|| format!("cannot write {}", path.display()))?;
                eprintln!(
                    "exported {count} individuals of run {run_id} to {}",
                    path.display()
                );
                Ok(())
            }
        }
    })
}

fn finish(mut out: impl Write) -> std::io::Result<()> {
    out.flush()
}

/// A temporary file in `path`'s folder, renamed over `path` once the export is complete.
fn temporary_file_beside(path: &Path) -> anyhow::Result<tempfile::NamedTempFile> {
    let folder = match path.parent() {
        Some(parent) if !parent.as_os_str().is_empty() => parent,
        _ => Path::new("."),
    };
    tempfile::NamedTempFile::new_in(folder)
        .with_context(|| format!("cannot write {}", path.display()))
}

/// What an export of one run writes: its format and the width of its rows.
struct Export {
    format: ExportFormat,
    trials: usize,
    /// The genome length when the weights are written.
    weights: Option<usize>,
}

/// One individual as a JSON line.
#[derive(Serialize)]
struct JsonIndividual<'a> {
    generation: u32,
    index: u32,
    genome_id: i64,
    fitness: Option<f64>,
    trials: &'a [Option<f64>],
    #[serde(skip_serializing_if = "Option::is_none")]
    weights: Option<&'a [f64]>,
}

impl Export {
    fn of(run: &pb::Run, format: ExportFormat, genomes: bool) -> anyhow::Result<Export> {
        let parameters = run.parameters.unwrap_or_default();
        let behaviour: Behaviour = behaviour_from_proto(parameters.behaviour)
            .ok_or_else(|| anyhow!("run {} has no known behaviour", run.run_id))?;
        Ok(Export {
            format,
            trials: parameters.trials_per_genome as usize,
            weights: genomes.then(|| behaviour.genome_length()),
        })
    }

    fn header(&self) -> Vec<String> {
        let mut header: Vec<String> = ["generation", "index", "genome_id", "fitness"]
            .map(str::to_owned)
            .into();
        header.extend((0..self.trials).map(|trial| format!("trial_{trial}")));
        header.extend((0..self.weights.unwrap_or(0)).map(|weight| format!("weight_{weight}")));
        header
    }

    /// Writes the stream's individuals to `out` as they come; gives `out` back with how many
    /// individuals it holds.
    async fn write<W: Write>(
        &self,
        config: &ClientConfig,
        run_id: RunId,
        mut stream: tonic::Streaming<pb::ExportPage>,
        out: W,
    ) -> anyhow::Result<(W, u64)> {
        let mut sink = match self.format {
            ExportFormat::Csv => {
                let mut table = csv::Writer::from_writer(out);
                table.write_record(self.header())?;
                Sink::Csv(Box::new(table))
            }
            ExportFormat::Jsonl => Sink::Jsonl(out),
        };
        let mut count = 0u64;
        // On a terminal, a count of what has arrived (a large run takes a while); nothing
        // otherwise (indicatif draws only to a terminal).
        let progress = indicatif::ProgressBar::new_spinner();
        progress.set_message(format!("exporting run {run_id}"));
        progress.enable_steady_tick(std::time::Duration::from_millis(200));
        loop {
            let page = match stream.message().await {
                Ok(Some(page)) => page,
                Ok(None) => break,
                Err(status) => {
                    progress.finish_and_clear();
                    let error = call_error(config, "ExportRun", status).await;
                    bail!(
                        "the export of run {run_id} broke off after {count} individuals: {error}"
                    );
                }
            };
            for individual in page.individuals {
                self.write_one(&mut sink, &individual)
                    .with_context(|| format!("cannot write the export of run {run_id}"))?;
                count += 1;
            }
            progress.set_message(format!("exporting run {run_id}: {count} individuals"));
        }
        progress.finish_and_clear();
        let out = match sink {
            Sink::Csv(table) => table
                .into_inner()
                .map_err(|error| anyhow!("cannot write the export: {}", error.error()))?,
            Sink::Jsonl(out) => out,
        };
        Ok((out, count))
    }

    fn write_one<W: Write>(
        &self,
        sink: &mut Sink<W>,
        individual: &pb::ExportedIndividual,
    ) -> anyhow::Result<()> {
        let mut trials = vec![None; self.trials];
        if individual.trials_done.len() != individual.trial_fitnesses.len() {
            bail!(
                "the server sent {} trial numbers for {} trial fitnesses of genome {}",
                individual.trials_done.len(),
                individual.trial_fitnesses.len(),
                individual.genome_id
            );
        }
        for (&trial, &fitness) in individual
            .trials_done
            .iter()
            .zip(&individual.trial_fitnesses)
        {
            let slot = trials.get_mut(trial as usize).ok_or_else(|| {
                anyhow!(
                    "the server sent trial {trial} of genome {} in a run of {} trials",
                    individual.genome_id,
                    self.trials
                )
            })?;
            *slot = Some(fitness);
        }
        let weights = match self.weights {
            Some(length) if individual.weights.len() != length => bail!(
                "the server sent {} weights for genome {}, which has {length}",
                individual.weights.len(),
                individual.genome_id
            ),
            Some(_) => Some(individual.weights.as_slice()),
            None => None,
        };
        match sink {
            Sink::Csv(table) => {
                let number = |value: Option<f64>| value.map_or_else(String::new, |v| v.to_string());
                let mut row = vec![
                    individual.generation.to_string(),
                    individual.index.to_string(),
                    individual.genome_id.to_string(),
                    number(individual.fitness),
                ];
                row.extend(trials.iter().map(|&trial| number(trial)));
                row.extend(weights.unwrap_or_default().iter().map(f64::to_string));
                table.write_record(&row)?;
            }
            Sink::Jsonl(out) => {
                let line = JsonIndividual {
                    generation: individual.generation,
                    index: individual.index,
                    genome_id: individual.genome_id,
                    fitness: individual.fitness,
                    trials: &trials,
                    weights,
                };
                serde_json::to_writer(&mut *out, &line)?;
                out.write_all(b"\n")?;
            }
        }
        Ok(())
    }
}

/// Where the rows go.
enum Sink<W: Write> {
    Csv(Box<csv::Writer<W>>),
    Jsonl(W),
}
