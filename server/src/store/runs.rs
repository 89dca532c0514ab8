//! Runs and generations: creating a run, starting a waiting one, writing a generation with its
//! jobs, completing a generation (statistics, the GA's next generation, or the end of the run),
//! and the read side (runs, best genomes, histories).

use std::sync::Arc;

use evo::run::{AfterGeneration, AfterSelection, RunState, Scored};
use evo::{Behaviour, GenomeId, Parentage, RunId};
use sqlx::Row;

use super::{
    Changes, Conn, DbRow, Engine, GenerationRecord, GenomeInsert, GenomePage, GenomeRecord,
    JobInsert, RunHistory, RunSummary, behaviour_from_text,
    book::{NewJobs, OpenJob},
    insert_genomes, insert_pending_jobs, set_genome_fitness, weights_from_blob, weights_to_blob,
    work::to_the_end,
};
use crate::{
    error::{Error, Result},
    params::RunParams,
};

/// A stored run state; a text that names none is a corrupt store, not a running run.
fn parse_state(text: &str) -> Result<RunState> {
    RunState::parse(text).map_err(|e| Error::Corrupt(e.to_string()))
}

const RUN_QUERY: &str = "SELECT r.*, \
    (SELECT best_fitness FROM generations g WHERE g.run_id = r.run_id AND g.kind = 'evolution' \
        AND g.completed_unix_ms IS NOT NULL ORDER BY g.generation DESC LIMIT 1) AS best, \
    (SELECT mean_fitness FROM generations g WHERE g.run_id = r.run_id AND g.kind = 'evolution' \
        AND g.completed_unix_ms IS NOT NULL ORDER BY g.generation DESC LIMIT 1) AS mean, \
    (SELECT kind FROM generations g WHERE g.run_id = r.run_id \
        AND g.generation = r.generation) AS generation_kind, \
    (SELECT jobs_done FROM generations g WHERE g.run_id = r.run_id \
        AND g.generation = r.generation) AS generation_done, \
    (SELECT jobs_total FROM generations g WHERE g.run_id = r.run_id \
        AND g.generation = r.generation) AS generation_total, \
    (SELECT COUNT(*) FROM generations g WHERE g.run_id = r.run_id \
        AND g.kind = 'evolution') AS evolved_generations \
    FROM runs r";

fn run_from_row(row: &DbRow) -> Result<RunSummary> {
    let params = params_from_row(row)?;
    let state: String = row.try_get("state")?;
    Ok(RunSummary {
        run_id: RunId(row.try_get("run_id")?),
        name: row.try_get("name")?,
        params,
        state: parse_state(&state)?,
        generation: row.try_get::<i64, _>("generation")? as u32,
        best_fitness: row.try_get("best")?,
        mean_fitness: row.try_get("mean")?,
        jobs_done: row.try_get::<i64, _>("jobs_done")? as u64,
        jobs_total: row.try_get::<i64, _>("jobs_total")? as u64,
        generation_jobs_done: row
            .try_get::<Option<i64>, _>("generation_done")?
            .unwrap_or(0) as u64,
        generation_jobs_total: row
            .try_get::<Option<i64>, _>("generation_total")?
            .unwrap_or(0) as u64,
        selection_round: row
            .try_get::<Option<String>, _>("generation_kind")?
            .is_some_and(|kind| kind == "selection"),
        output_genome_id: row
            .try_get::<Option<i64>, _>("output_genome_id")?
            .map(GenomeId),
        evolved_generations: row.try_get::<i64, _>("evolved_generations")? as u32,
    })
}

/// The genome ids a foraging job carries besides its own genome (none for the slot the job's
/// genome fills).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(crate) struct ForagingInputs {
    pub wall_seek: Option<GenomeId>,
    pub corner_seek: Option<GenomeId>,
    pub cylinder_seek: Option<GenomeId>,
}

impl Engine {
    /// True when the database holds no run at all.
    pub async fn is_empty(&self) -> Result<bool> {
        let count: i64 = sqlx::query_scalar("SELECT COUNT(*) FROM runs")
            .fetch_one(&self.writer)
            .await?;
        Ok(count == 0)
    }

    /// True when some run is running or waiting: its jobs are pending or leased, or will be.
    pub async fn has_open_runs(&self) -> Result<bool> {
        let open: Option<i64> = sqlx::query_scalar(
            "SELECT CAST(1 AS BIGINT) FROM runs WHERE state <> 'finished' LIMIT 1",
        )
        .fetch_optional(&self.reader)
        .await?;
        Ok(open.is_some())
    }

    /// Runs `write` in one durable transaction ([`Engine::durable_write`]) with the list of the
    /// jobs it writes, and hands them to the lease book once it has committed.
    async fn write_jobs<T>(
        &self,
        write: impl AsyncFnOnce(&mut Conn, &mut NewJobs) -> Result<T>,
    ) -> Result<T> {
        let (value, fresh) = self
            .durable_write(async |conn: &mut Conn| {
                let mut fresh = NewJobs::default();
                let value = write(conn, &mut fresh).await?;
                Ok((value, fresh))
            })
            .await?;
        self.add_to_book(fresh);
        Ok(value)
    }

    /// Creates a run. With `depends_on` runs that have not all finished it waits; otherwise it
    /// starts at once (a salience run needs finished wall-seek, corner-seek and cylinder-seek runs
    /// among its dependencies). Returns the run id and the changes.
    pub async fn create_run(
        &self,
        name: &str,
        params: &RunParams,
        depends_on: &[RunId],
        now: i64,
    ) -> Result<(RunId, Changes)> {
        let engine = self.clone();
        let (name, params, depends_on) = (name.to_owned(), params.clone(), depends_on.to_vec());
        to_the_end(async move {
            engine
                .write_jobs(async |conn: &mut Conn, fresh: &mut NewJobs| {
                    create_run_in(conn, &name, &params, &depends_on, now, fresh).await
                })
                .await
        })
        .await
    }

    /// Stores a network trained on the server (cylinder-seek) as a finished run of one genome, and
    /// starts the runs that were waiting for it.
    pub async fn create_trained_run(
        &self,
        name: &str,
        params: &RunParams,
        weights: &[f64],
        now: i64,
    ) -> Result<(RunId, Changes)> {
        let engine = self.clone();
        let (name, params, weights) = (name.to_owned(), params.clone(), weights.to_vec());
        to_the_end(async move {
            engine
                .write_jobs(async |conn: &mut Conn, fresh: &mut NewJobs| {
                    create_trained_run_in(conn, &name, &params, &weights, now, fresh).await
                })
                .await
        })
        .await
    }

    /// Creates the default experiment in one transaction, so a crash leaves either all of it or
    /// none: the wall-seek run, the trained cylinder-seek network (when given), the corner-seek
    /// run (waiting for both when its selection round is in foraging trials) and the salience
    /// run waiting for the three. Returns the run ids in the order wall-seek, corner-seek,
    /// cylinder-seek, salience (the ids themselves are in creation order).
    pub async fn create_experiment(
        &self,
        runs: &[RunParams; 4],
        cylinder_weights: Option<&[f64]>,
        now: i64,
    ) -> Result<(Vec<RunId>, Changes)> {
        let engine = self.clone();
        let runs = runs.clone();
        let cylinder_weights = cylinder_weights.map(<[f64]>::to_vec);
        to_the_end(async move {
            engine
                .create_experiment_in(&runs, cylinder_weights.as_deref(), now)
                .await
        })
        .await
    }

    /// [`Engine::create_experiment`]'s write, with the book told of its jobs.
    async fn create_experiment_in(
        &self,
        [wall, corner, cylinder, salience]: &[RunParams; 4],
        cylinder_weights: Option<&[f64]>,
        now: i64,
    ) -> Result<(Vec<RunId>, Changes)> {
        let (ids, mut changes) = self
            .write_jobs(async |tx: &mut Conn, fresh: &mut NewJobs| {
                let mut created =
                    vec![create_run_in(&mut *tx, "wall-seek", wall, &[], now, fresh).await?];
                match cylinder_weights {
                    Some(weights) => {
                        let trained = create_trained_run_in(
                            &mut *tx,
                            "cylinder-seek",
                            cylinder,
                            weights,
                            now,
                            fresh,
                        )
                        .await?;
                        // A corner-seek run that selects in foraging trials needs wall-seek's output
                        // and the trained network before its selection round: it waits for both.
                        let corner_inputs = if corner.selection_in_foraging {
                            vec![created[0].0, trained.0]
                        } else {
                            Vec::new()
                        };
                        created.push(
                            create_run_in(
                                &mut *tx,
                                "corner-seek",
                                corner,
                                &corner_inputs,
                                now,
                                fresh,
                            )
                            .await?,
                        );
                        created.push(trained);
                        let inputs = [created[0].0, created[1].0, created[2].0];
                        created.push(
                            create_run_in(&mut *tx, "salience", salience, &inputs, now, fresh)
                                .await?,
                        );
                    }
                    None => {
                        let corner = RunParams {
                            selection_in_foraging: false,
                            ..corner.clone()
                        };
                        created.push(
                            create_run_in(&mut *tx, "corner-seek", &corner, &[], now, fresh)
                                .await?,
                        );
                    }
                }
                let ids: Vec<RunId> = created.iter().map(|(id, _)| *id).collect();
                let changes = Changes {
                    runs: created.into_iter().flat_map(|(_, c)| c.runs).collect(),
                };
                Ok((ids, changes))
            })
            .await?;
        changes.runs.sort_unstable();
        changes.runs.dedup();
        Ok((ids, changes))
    }

    /// The newest run of a behaviour, if any.
    pub async fn newest_run_of(&self, behaviour: Behaviour) -> Result<Option<RunId>> {
        let newest: Option<i64> =
            sqlx::query_scalar("SELECT MAX(run_id) FROM runs WHERE behaviour = $1")
                .bind(behaviour.name())
                .fetch_one(&self.reader)
                .await?;
        Ok(newest.map(RunId))
    }

    /// Every run, oldest first.
    pub async fn list_runs(&self) -> Result<Vec<RunSummary>> {
        let rows = sqlx::query(sqlx::AssertSqlSafe(format!(
            "{RUN_QUERY} ORDER BY r.run_id"
        )))
        .fetch_all(&self.reader)
        .await?;
        rows.iter().map(run_from_row).collect()
    }

    /// One run.
    pub async fn run(&self, run_id: RunId) -> Result<RunSummary> {
        let row = sqlx::query(sqlx::AssertSqlSafe(format!(
            "{RUN_QUERY} WHERE r.run_id = $1"
        )))
        .bind(run_id.0)
        .fetch_optional(&self.reader)
        .await?
        .ok_or_else(|| Error::NotFound(format!("no run {run_id}")))?;
        run_from_row(&row)
    }

    /// The best evaluated genome of a run (when given) or of the newest run of `behaviour`
    /// that has one. Trained runs' single genome counts as evaluated.
    pub async fn best_genome(
        &self,
        behaviour: Option<Behaviour>,
        run_id: Option<RunId>,
    ) -> Result<GenomeRecord> {
        let mut conn = self.reader.acquire().await?;
        let run_id = if let Some(run_id) = run_id {
            let params = load_params(&mut conn, run_id).await?;
            if let Some(behaviour) = behaviour
                && behaviour != params.behaviour
            {
                return Err(Error::InvalidArgument(format!(
                    "run {run_id} evolves {}, not {behaviour}",
                    params.behaviour
                )));
            }
            run_id
        } else {
            let behaviour = behaviour
                .ok_or_else(|| Error::InvalidArgument("give a behaviour or a run id".to_owned()))?;
            let found: Option<i64> = sqlx::query_scalar(
                "SELECT r.run_id FROM runs r WHERE r.behaviour = $1 AND EXISTS (SELECT 1 FROM \
                 genomes g WHERE g.run_id = r.run_id AND (g.fitness IS NOT NULL OR \
                 r.behaviour = 'cylinder-seek')) ORDER BY r.run_id DESC LIMIT 1",
            )
            .bind(behaviour.name())
            .fetch_optional(&mut *conn)
            .await?;
            found.map(RunId).ok_or_else(|| {
                Error::NotFound(format!(
                    "no {behaviour} genome has been evaluated yet (no finished generation)"
                ))
            })?
        };
        let genome_id = best_genome_id(&mut conn, run_id).await?.ok_or_else(|| {
            Error::NotFound(format!(
                "run {run_id} has no evaluated genome yet (no finished generation)"
            ))
        })?;
        let mut genomes = load_genomes(&mut conn, GenomeFilter::One(genome_id)).await?;
        genomes
            .pop()
            .ok_or_else(|| Error::Corrupt(format!("genome {genome_id} vanished")))
    }

    /// Per-generation statistics of a run and, on request, a page of its genomes (generation,
    /// then index order). The statistics come with the first page only (or with no genomes).
    pub async fn history(&self, run_id: RunId, genomes: Option<GenomePage>) -> Result<RunHistory> {
        let run = self.run(run_id).await?;
        let mut conn = self.reader.acquire().await?;
        if let Some(page) = genomes.filter(|page| page.offset > 0) {
            let (genomes, next_genome_offset) = load_genome_page(&mut conn, run_id, page).await?;
            return Ok(RunHistory {
                run,
                generations: Vec::new(),
                genomes,
                next_genome_offset,
            });
        }
        let generations = sqlx::query(
            "SELECT generation, best_fitness, mean_fitness, worst_fitness FROM generations \
             WHERE run_id = $1 AND kind = 'evolution' AND completed_unix_ms IS NOT NULL \
             AND best_fitness IS NOT NULL ORDER BY generation",
        )
        .bind(run_id.0)
        .fetch_all(&mut *conn)
        .await?
        .iter()
        .map(|row| {
            Ok(GenerationRecord {
                generation: row.try_get::<i64, _>("generation")? as u32,
                best_fitness: row.try_get("best_fitness")?,
                mean_fitness: row.try_get("mean_fitness")?,
                worst_fitness: row.try_get("worst_fitness")?,
            })
        })
        .collect::<Result<Vec<_>>>()?;
        let (genomes, next_genome_offset) = match genomes {
            Some(page) => load_genome_page(&mut conn, run_id, page).await?,
            None => (Vec::new(), None),
        };
        Ok(RunHistory {
            run,
            generations,
            genomes,
            next_genome_offset,
        })
    }
}

/// A run's output: the genome its selection round chose, or else the evolved genome with the
/// highest stored fitness (the lowest id on ties).
async fn best_genome_id(conn: &mut Conn, run_id: RunId) -> Result<Option<GenomeId>> {
    let chosen: Option<i64> =
        sqlx::query_scalar("SELECT output_genome_id FROM runs WHERE run_id = $1")
            .bind(run_id.0)
            .fetch_optional(&mut *conn)
            .await?
            .flatten();
    if let Some(chosen) = chosen {
        return Ok(Some(GenomeId(chosen)));
    }
    let best: Option<i64> = sqlx::query_scalar(
        "SELECT g.genome_id FROM genomes g JOIN runs r ON r.run_id = g.run_id \
         JOIN generations n ON n.run_id = g.run_id AND n.generation = g.generation \
         WHERE g.run_id = $1 AND n.kind = 'evolution' \
         AND (g.fitness IS NOT NULL OR r.behaviour = 'cylinder-seek') \
         ORDER BY g.fitness DESC, g.genome_id LIMIT 1",
    )
    .bind(run_id.0)
    .fetch_optional(&mut *conn)
    .await?;
    Ok(best.map(GenomeId))
}

/// Which genomes [`load_genomes`] reads.
#[derive(Clone, Copy, Debug)]
enum GenomeFilter {
    /// One genome.
    One(GenomeId),
    /// A run's evolved generations (not its selection round's copies), `limit` genomes from
    /// `offset`.
    EvolvedOf(RunId, GenomePage),
}

/// A page of `run_id`'s evolved genomes, and where the next page starts if any genome is left.
async fn load_genome_page(
    conn: &mut Conn,
    run_id: RunId,
    page: GenomePage,
) -> Result<(Vec<GenomeRecord>, Option<u64>)> {
    let page = GenomePage {
        offset: page.offset,
        limit: page.limit.max(1),
    };
    // One genome past the page tells whether another page follows.
    let mut genomes = load_genomes(
        conn,
        GenomeFilter::EvolvedOf(
            run_id,
            GenomePage {
                offset: page.offset,
                limit: page.limit.saturating_add(1),
            },
        ),
    )
    .await?;
    let more = genomes.len() as u64 > page.limit;
    genomes.truncate(page.limit as usize);
    Ok((
        genomes,
        more.then(|| page.offset.saturating_add(page.limit)),
    ))
}

async fn load_genomes(conn: &mut Conn, filter: GenomeFilter) -> Result<Vec<GenomeRecord>> {
    let (filter, key, page) = match filter {
        GenomeFilter::One(genome_id) => ("g.genome_id = $1", genome_id.0, None),
        GenomeFilter::EvolvedOf(run_id, page) => (
            "g.run_id = $1 AND EXISTS (SELECT 1 FROM generations n WHERE n.run_id = g.run_id \
             AND n.generation = g.generation AND n.kind = 'evolution')",
            run_id.0,
            Some(page),
        ),
    };
    let sql = format!(
        "SELECT g.genome_id, g.run_id, g.generation, g.idx, g.weights, g.fitness, g.parent_a, \
         g.parent_b, r.behaviour FROM genomes g JOIN runs r ON r.run_id = g.run_id WHERE {filter} \
         ORDER BY g.generation, g.idx{}",
        if page.is_some() {
            " LIMIT $2 OFFSET $3"
        } else {
            ""
        }
    );
    let mut query = sqlx::query(sqlx::AssertSqlSafe(sql)).bind(key);
    if let Some(page) = page {
        // SQLite's integers are i64: a page past that is simply empty.
        query = query
            .bind(i64::try_from(page.limit).unwrap_or(i64::MAX))
            .bind(i64::try_from(page.offset).unwrap_or(i64::MAX));
    }
    let rows = query.fetch_all(&mut *conn).await?;
    rows.iter()
        .map(|row| {
            let behaviour: String = row.try_get("behaviour")?;
            let blob: Vec<u8> = row.try_get("weights")?;
            let parents = [
                row.try_get::<Option<i64>, _>("parent_a")?,
                row.try_get("parent_b")?,
            ];
            Ok(GenomeRecord {
                genome_id: GenomeId(row.try_get("genome_id")?),
                run_id: RunId(row.try_get("run_id")?),
                generation: row.try_get::<i64, _>("generation")? as u32,
                index: row.try_get::<i64, _>("idx")? as u32,
                behaviour: super::behaviour_from_text(&behaviour)?,
                weights: weights_from_blob(&blob)?,
                fitness: row.try_get("fitness")?,
                parents: parents.into_iter().flatten().map(GenomeId).collect(),
            })
        })
        .collect()
}

async fn insert_run(
    conn: &mut Conn,
    name: &str,
    params: &RunParams,
    depends_on: &[RunId],
    state: RunState,
    now: i64,
) -> Result<RunId> {
    let depends = format!(
        "[{}]",
        depends_on
            .iter()
            .map(RunId::to_string)
            .collect::<Vec<_>>()
            .join(",")
    );
    let run_id: i64 = sqlx::query_scalar(
        "INSERT INTO runs (name, behaviour, state, population, generations, trials_per_genome, \
         seed, mutation_probability, per_gene_mutation_rate, crossover_probability, elites, \
         tournament_size, target_fitness, control_steps, foraging_duration_seconds, initial_range, \
         selection_candidates, selection_trials, selection_in_foraging, islands, depends_on, \
         created_unix_ms, selection_finalists, selection_final_trials) \
         VALUES ($1, $2, $3, $4, $5, $6, $7, $8, $9, $10, $11, $12, $13, $14, $15, $16, $17, $18, $19, $20, $21, $22, $23, $24) \
         RETURNING run_id",
    )
    .bind(name)
    .bind(params.behaviour.name())
    .bind(state.as_str())
    .bind(i64::from(params.population))
    .bind(i64::from(params.generations))
    .bind(i64::from(params.trials_per_genome))
    .bind(params.seed as i64)
    .bind(params.mutation_probability)
    .bind(params.per_gene_mutation_rate)
    .bind(params.crossover_probability)
    .bind(i64::from(params.elites))
    .bind(i64::from(params.tournament_size))
    .bind(params.target_fitness)
    .bind(i64::from(params.control_steps))
    .bind(params.foraging_duration_seconds)
    .bind(params.initial_range)
    .bind(i64::from(params.selection_candidates))
    .bind(i64::from(params.selection_trials))
    .bind(i64::from(params.selection_in_foraging))
    .bind(i64::from(params.islands))
    .bind(depends)
    .bind(now)
    .bind(i64::from(params.selection_finalists))
    .bind(i64::from(params.selection_final_trials))
    .fetch_one(&mut *conn)
    .await?;
    Ok(RunId(run_id))
}

async fn dependencies_finished(conn: &mut Conn, depends_on: &[RunId]) -> Result<bool> {
    for &run_id in depends_on {
        let state: Option<String> = sqlx::query_scalar("SELECT state FROM runs WHERE run_id = $1")
            .bind(run_id.0)
            .fetch_optional(&mut *conn)
            .await?;
        if state.as_deref().map(parse_state).transpose()? != Some(RunState::Finished) {
            return Ok(false);
        }
    }
    Ok(true)
}

/// Starts every waiting run whose dependencies have all finished; returns their ids.
pub(crate) async fn start_waiting_runs(
    conn: &mut Conn,
    now: i64,
    fresh: &mut NewJobs,
) -> Result<Vec<RunId>> {
    let waiting =
        sqlx::query("SELECT run_id, depends_on FROM runs WHERE state = 'waiting' ORDER BY run_id")
            .fetch_all(&mut *conn)
            .await?;
    let mut started = Vec::new();
    for row in waiting {
        let run_id = RunId(row.try_get("run_id")?);
        let depends: String = row.try_get("depends_on")?;
        let depends_on = parse_depends(&depends)?;
        if dependencies_finished(conn, &depends_on).await? {
            // A run that cannot start (its dependencies lack a genome it needs) stays waiting;
            // it must not make the write that finished its dependencies fail. start_run checks
            // this before it writes anything.
            match start_run(conn, run_id, now, fresh).await {
                Ok(()) => started.push(run_id),
                Err(Error::FailedPrecondition(reason)) => {
                    tracing::warn!("run {run_id} stays waiting: {reason}")
                }
                Err(error) => return Err(error),
            }
        }
    }
    Ok(started)
}

fn parse_depends(text: &str) -> Result<Vec<RunId>> {
    let inner = text.trim().trim_start_matches('[').trim_end_matches(']');
    inner
        .split(',')
        .map(str::trim)
        .filter(|s| !s.is_empty())
        .map(|s| {
            s.parse::<i64>()
                .map(RunId)
                .map_err(|_| Error::Corrupt(format!("depends_on {text:?}")))
        })
        .collect()
}

/// Moves a run to RUNNING and writes its first generation (a salience run first fixes the
/// behaviour genomes its jobs carry: the best of its dependencies of each behaviour).
async fn start_run(conn: &mut Conn, run_id: RunId, now: i64, fresh: &mut NewJobs) -> Result<()> {
    let params = load_params(conn, run_id).await?;
    if params.behaviour == Behaviour::Salience || params.selection_in_foraging {
        let depends: String = sqlx::query_scalar("SELECT depends_on FROM runs WHERE run_id = $1")
            .bind(run_id.0)
            .fetch_one(&mut *conn)
            .await?;
        let found = behaviour_inputs(conn, &parse_depends(&depends)?).await?;
        let needed = [
            Behaviour::WallSeek,
            Behaviour::CornerSeek,
            Behaviour::CylinderSeek,
        ]
        .map(|b| b != params.behaviour);
        if found
            .iter()
            .zip(needed)
            .any(|(id, needed)| needed && id.is_none())
        {
            let which = if params.selection_in_foraging {
                " that selects in foraging trials"
            } else {
                ""
            };
            return Err(Error::FailedPrecondition(format!(
                "a {} run{which} needs finished runs of the other behaviours (wall-seek, \
                 corner-seek, cylinder-seek) to depend on",
                params.behaviour
            )));
        }
        let [wall_seek, corner_seek, cylinder_seek] = found;
        sqlx::query(
            "UPDATE runs SET wall_seek_genome_id = $1, corner_seek_genome_id = $2, \
             cylinder_seek_genome_id = $3 WHERE run_id = $4",
        )
        .bind(
            wall_seek
                .filter(|_| params.behaviour != Behaviour::WallSeek)
                .map(|id| id.0),
        )
        .bind(
            corner_seek
                .filter(|_| params.behaviour != Behaviour::CornerSeek)
                .map(|id| id.0),
        )
        .bind(cylinder_seek.map(|id| id.0))
        .bind(run_id.0)
        .execute(&mut *conn)
        .await?;
    }
    sqlx::query("UPDATE runs SET state = $1 WHERE run_id = $2")
        .bind(RunState::Running.as_str())
        .bind(run_id.0)
        .execute(&mut *conn)
        .await?;
    let genomes = evo::run::first_generation(&params.plan())
        .map_err(|e| Error::InvalidArgument(e.to_string()))?;
    let genomes = genomes
        .into_iter()
        .map(|genes| NewGenome::new(genes, None, None))
        .collect::<Vec<_>>();
    insert_generation(conn, run_id, &params, 0, &genomes, now, fresh).await
}

/// The output genome of each behaviour among `depends_on` (wall-seek, corner-seek,
/// cylinder-seek), where there is one.
async fn behaviour_inputs(conn: &mut Conn, depends_on: &[RunId]) -> Result<[Option<GenomeId>; 3]> {
    let mut found = [None, None, None];
    for &dependency in depends_on {
        let params = load_params(conn, dependency).await?;
        let slot = match params.behaviour {
            Behaviour::WallSeek => 0,
            Behaviour::CornerSeek => 1,
            Behaviour::CylinderSeek => 2,
            Behaviour::Salience => continue,
        };
        found[slot] = best_genome_id(conn, dependency).await?;
    }
    Ok(found)
}

/// A genome about to be stored: its genes and the stored genomes it came from (an elite or a
/// selection candidate has only `parent_a`, its original; a first-generation genome neither).
struct NewGenome {
    genes: Vec<f64>,
    parent_a: Option<GenomeId>,
    parent_b: Option<GenomeId>,
}

impl NewGenome {
    fn new(genes: Vec<f64>, parent_a: Option<GenomeId>, parent_b: Option<GenomeId>) -> Self {
        NewGenome {
            genes,
            parent_a,
            parent_b,
        }
    }
}

/// Writes generation `generation` of a run: its genomes (with parents), one job per trial, and
/// the run's counters.
async fn insert_generation(
    conn: &mut Conn,
    run_id: RunId,
    params: &RunParams,
    generation: u32,
    genomes: &[NewGenome],
    now: i64,
    fresh: &mut NewJobs,
) -> Result<()> {
    let plan = params.plan();
    let trial_jobs = evo::run::generation_jobs(&plan, generation, genomes.len());
    let round = Round {
        run_id,
        generation,
        kind: GenerationKind::Evolution,
        genomes,
        trial_jobs: &trial_jobs,
    };
    insert_round(conn, round, now, fresh).await
}

/// What a generation row holds.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum GenerationKind {
    /// Genomes bred by the GA.
    Evolution,
    /// The selection round's candidates, or its final's finalists.
    Selection,
}

impl GenerationKind {
    fn text(self) -> &'static str {
        match self {
            GenerationKind::Evolution => "evolution",
            GenerationKind::Selection => "selection",
        }
    }

    fn parse(text: &str) -> Result<GenerationKind> {
        match text {
            "evolution" => Ok(GenerationKind::Evolution),
            "selection" => Ok(GenerationKind::Selection),
            other => Err(Error::Corrupt(format!("unknown generation kind {other:?}"))),
        }
    }
}

/// A generation about to be written: its row, its genomes and the jobs the engine gave for them.
struct Round<'a> {
    run_id: RunId,
    generation: u32,
    kind: GenerationKind,
    genomes: &'a [NewGenome],
    trial_jobs: &'a [evo::run::TrialJob],
}

/// Writes one generation row, its genomes and its jobs, which it adds to `fresh` for the lease
/// book.
async fn insert_round(
    conn: &mut Conn,
    round: Round<'_>,
    now: i64,
    fresh: &mut NewJobs,
) -> Result<()> {
    let Round {
        run_id,
        generation,
        kind,
        genomes,
        trial_jobs,
    } = round;
    let jobs = trial_jobs.len() as i64;
    sqlx::query(
        "INSERT INTO generations (run_id, generation, jobs_total, created_unix_ms, kind) \
         VALUES ($1, $2, $3, $4, $5)",
    )
    .bind(run_id.0)
    .bind(i64::from(generation))
    .bind(jobs)
    .bind(now)
    .bind(kind.text())
    .execute(&mut *conn)
    .await?;
    // Bulk inserts: a generation of thousands of genomes is a few statements, not thousands.
    let rows: Vec<GenomeInsert> = genomes
        .iter()
        .map(|genome| GenomeInsert {
            weights: weights_to_blob(&genome.genes),
            parent_a: genome.parent_a.map(|id| id.0),
            parent_b: genome.parent_b.map(|id| id.0),
        })
        .collect();
    let mut genome_ids: Vec<Option<GenomeId>> = vec![None; genomes.len()];
    for (index, genome_id) in insert_genomes(conn, run_id.0, i64::from(generation), rows).await? {
        let slot = usize::try_from(index)
            .ok()
            .and_then(|index| genome_ids.get_mut(index))
            .ok_or_else(|| Error::Corrupt(format!("a new genome at index {index}")))?;
        *slot = Some(GenomeId(genome_id));
    }
    let genome_ids = genome_ids
        .into_iter()
        .collect::<Option<Vec<GenomeId>>>()
        .ok_or_else(|| Error::Corrupt("a new genome was not inserted".into()))?;
    let jobs_rows: Vec<JobInsert> = trial_jobs
        .iter()
        .map(|job| JobInsert {
            genome_id: genome_ids[job.genome_index as usize].0,
            trial: i64::from(job.trial),
            seed: job.seed as i64,
        })
        .collect();
    let job_ids = insert_pending_jobs(conn, run_id.0, i64::from(generation), &jobs_rows).await?;
    let genes: Vec<Arc<Vec<f64>>> = genomes
        .iter()
        .map(|genome| Arc::new(genome.genes.clone()))
        .collect();
    for (job, job_id) in trial_jobs.iter().zip(job_ids) {
        fresh.push(
            job_id,
            OpenJob {
                run_id,
                generation,
                seed: job.seed,
                selection_round: kind == GenerationKind::Selection,
                genes: genes[job.genome_index as usize].clone(),
            },
        );
    }
    sqlx::query("UPDATE runs SET generation = $1, jobs_total = jobs_total + $2 WHERE run_id = $3")
        .bind(i64::from(generation))
        .bind(jobs)
        .bind(run_id.0)
        .execute(&mut *conn)
        .await?;
    Ok(())
}

/// A genome of a completed generation, with its trials' results in trial order.
struct CompletedGenome {
    genome_id: GenomeId,
    genes: Vec<f64>,
    /// The original of a selection-round candidate (or an elite's or child's first parent).
    parent: Option<GenomeId>,
    trials: Vec<f64>,
}

/// Completes a generation whose jobs are all done: each genome's fitness (the mean of its trials,
/// summed in trial order), the generation's statistics, then what the run engine says comes
/// next: the next generation, the selection round, or the end of the run (waiting runs that
/// depended on it start). A completed selection round sets the run's output and ends it.
/// Returns the ids of the runs whose state or generation changed.
pub(crate) async fn complete_generation(
    conn: &mut Conn,
    run_id: RunId,
    generation: u32,
    now: i64,
    fresh: &mut NewJobs,
) -> Result<Vec<RunId>> {
    let params = load_params(conn, run_id).await?;
    let plan = params.plan();
    let kind: String =
        sqlx::query_scalar("SELECT kind FROM generations WHERE run_id = $1 AND generation = $2")
            .bind(run_id.0)
            .bind(i64::from(generation))
            .fetch_one(&mut *conn)
            .await?;
    let kind = GenerationKind::parse(&kind)?;
    let rows = sqlx::query(super::GENERATION_TRIALS)
        .bind(run_id.0)
        .bind(i64::from(generation))
        .fetch_all(&mut *conn)
        .await?;
    let mut genomes: Vec<CompletedGenome> = Vec::new();
    for row in &rows {
        let genome_id = GenomeId(row.try_get("genome_id")?);
        let fitness: Option<f64> = row.try_get("fitness")?;
        let fitness = fitness.ok_or_else(|| {
            Error::Corrupt(format!("a done job of genome {genome_id} has no fitness"))
        })?;
        match genomes.last_mut() {
            Some(last) if last.genome_id == genome_id => last.trials.push(fitness),
            _ => {
                let blob: Vec<u8> = row.try_get("weights")?;
                genomes.push(CompletedGenome {
                    genome_id,
                    genes: weights_from_blob(&blob)?,
                    parent: row.try_get::<Option<i64>, _>("parent_a")?.map(GenomeId),
                    trials: vec![fitness],
                });
            }
        }
    }
    let corrupt = |e: evo::run::RunError| {
        Error::Corrupt(format!("run {run_id} generation {generation}: {e}"))
    };
    let trials: Vec<Vec<f64>> = genomes.iter().map(|g| g.trials.clone()).collect();
    // A selection generation is the round, or its final when a round came before it.
    let is_final = kind == GenerationKind::Selection && {
        let earlier: i64 = sqlx::query_scalar(
            "SELECT COUNT(*) FROM generations WHERE run_id = $1 AND kind = 'selection' \
             AND generation < $2",
        )
        .bind(run_id.0)
        .bind(i64::from(generation))
        .fetch_one(&mut *conn)
        .await?;
        earlier > 0
    };
    let (fitness, after_selection) = match kind {
        GenerationKind::Evolution => (
            evo::run::genome_fitnesses(&plan, &trials).map_err(corrupt)?,
            None,
        ),
        GenerationKind::Selection if is_final => {
            let outcome = evo::run::choose_final(&plan, &trials).map_err(corrupt)?;
            let after = AfterSelection::Output(outcome.chosen);
            (outcome.held_out_fitness, Some(after))
        }
        GenerationKind::Selection => {
            let outcome = evo::run::choose_output(&plan, &trials).map_err(corrupt)?;
            let candidates: Vec<&[f64]> = genomes.iter().map(|g| g.genes.as_slice()).collect();
            let after = evo::run::after_selection(&plan, &outcome, &candidates);
            (outcome.held_out_fitness, Some(after))
        }
    };
    let ids: Vec<GenomeId> = genomes.iter().map(|g| g.genome_id).collect();
    let fitnesses: Vec<(i64, f64)> = ids
        .iter()
        .map(|id| id.0)
        .zip(fitness.iter().copied())
        .collect();
    set_genome_fitness(conn, &fitnesses).await?;
    let stats = evo::run::statistics(&fitness);
    sqlx::query(
        "UPDATE generations SET best_fitness = $1, mean_fitness = $2, worst_fitness = $3, \
         completed_unix_ms = $4 WHERE run_id = $5 AND generation = $6",
    )
    .bind(stats.best)
    .bind(stats.mean)
    .bind(stats.worst)
    .bind(now)
    .bind(run_id.0)
    .bind(i64::from(generation))
    .execute(&mut *conn)
    .await?;

    let mut changed = vec![run_id];
    if let Some(after) = after_selection {
        let original_of = |index: usize| {
            genomes[index].parent.ok_or_else(|| {
                Error::Corrupt(format!(
                    "selection candidate of run {run_id} has no original"
                ))
            })
        };
        match after {
            AfterSelection::Output(chosen) => {
                sqlx::query("UPDATE runs SET output_genome_id = $1 WHERE run_id = $2")
                    .bind(original_of(chosen)?.0)
                    .bind(run_id.0)
                    .execute(&mut *conn)
                    .await?;
                changed.extend(finish_run(conn, run_id, now, fresh).await?);
            }
            AfterSelection::Final(finalists) => {
                let copies = finalists
                    .iter()
                    .map(|&rank| {
                        Ok(NewGenome::new(
                            genomes[rank].genes.clone(),
                            Some(original_of(rank)?),
                            None,
                        ))
                    })
                    .collect::<Result<Vec<_>>>()?;
                let jobs = evo::run::final_jobs(&plan, &finalists);
                let round = Round {
                    run_id,
                    generation: generation + 1,
                    kind: GenerationKind::Selection,
                    genomes: &copies,
                    trial_jobs: &jobs,
                };
                insert_round(conn, round, now, fresh).await?;
            }
        }
        return Ok(changed);
    }
    let scored: Vec<(Vec<f64>, f64)> = genomes
        .into_iter()
        .zip(fitness)
        .map(|(genome, fitness)| (genome.genes, fitness))
        .collect();
    let outcome = evo::run::complete_generation(&plan, generation, &scored).map_err(corrupt)?;
    match outcome.after {
        AfterGeneration::Finished => changed.extend(finish_run(conn, run_id, now, fresh).await?),
        AfterGeneration::Select => {
            start_selection_round(conn, run_id, &plan, generation + 1, now, fresh).await?;
        }
        AfterGeneration::Next(offspring) => {
            let next: Vec<NewGenome> = offspring
                .into_iter()
                .map(|child| match child.parents {
                    Parentage::Elite(i) => NewGenome::new(child.genes, Some(ids[i]), None),
                    Parentage::Bred(a, b) => {
                        NewGenome::new(child.genes, Some(ids[a]), Some(ids[b]))
                    }
                })
                .collect();
            insert_generation(conn, run_id, &params, generation + 1, &next, now, fresh).await?;
        }
    }
    Ok(changed)
}

/// Marks a run finished and starts the waiting runs that were waiting only for it; returns their
/// ids.
async fn finish_run(
    conn: &mut Conn,
    run_id: RunId,
    now: i64,
    fresh: &mut NewJobs,
) -> Result<Vec<RunId>> {
    sqlx::query("UPDATE runs SET state = $1, finished_unix_ms = $2 WHERE run_id = $3")
        .bind(RunState::Finished.as_str())
        .bind(now)
        .bind(run_id.0)
        .execute(&mut *conn)
        .await?;
    start_waiting_runs(conn, now, fresh).await
}

/// An evolved genome of the run as the selection round reads it.
struct EvolvedGenome {
    genome_id: GenomeId,
    genes: Vec<f64>,
    fitness: f64,
}

/// Writes the selection round as generation `round`: the engine's candidates from every
/// evolved genome of the run, copied with their original as parent, and their held-out jobs.
async fn start_selection_round(
    conn: &mut Conn,
    run_id: RunId,
    plan: &evo::run::RunPlan,
    round: u32,
    now: i64,
    fresh: &mut NewJobs,
) -> Result<()> {
    let rows = sqlx::query(
        "SELECT g.genome_id, g.weights, g.fitness FROM genomes g JOIN generations n \
         ON n.run_id = g.run_id AND n.generation = g.generation \
         WHERE g.run_id = $1 AND n.kind = 'evolution' ORDER BY g.generation, g.idx",
    )
    .bind(run_id.0)
    .fetch_all(&mut *conn)
    .await?;
    let mut evolved: Vec<EvolvedGenome> = Vec::with_capacity(rows.len());
    for row in &rows {
        let genome_id = GenomeId(row.try_get("genome_id")?);
        let blob: Vec<u8> = row.try_get("weights")?;
        let fitness: Option<f64> = row.try_get("fitness")?;
        let fitness = fitness
            .ok_or_else(|| Error::Corrupt(format!("evolved genome {genome_id} has no fitness")))?;
        evolved.push(EvolvedGenome {
            genome_id,
            genes: weights_from_blob(&blob)?,
            fitness,
        });
    }
    let history: Vec<Scored<'_>> = evolved
        .iter()
        .map(|genome| Scored {
            genes: &genome.genes,
            fitness: genome.fitness,
        })
        .collect();
    let candidates: Vec<NewGenome> = evo::run::selection_candidates(plan, &history)
        .into_iter()
        .map(|index| {
            NewGenome::new(
                evolved[index].genes.clone(),
                Some(evolved[index].genome_id),
                None,
            )
        })
        .collect();
    let jobs = evo::run::selection_jobs(plan, candidates.len());
    let round = Round {
        run_id,
        generation: round,
        kind: GenerationKind::Selection,
        genomes: &candidates,
        trial_jobs: &jobs,
    };
    insert_round(conn, round, now, fresh).await
}

/// The weights of one genome.
pub(crate) async fn genome_weights(conn: &mut Conn, genome_id: GenomeId) -> Result<Vec<f64>> {
    let blob: Vec<u8> = sqlx::query_scalar("SELECT weights FROM genomes WHERE genome_id = $1")
        .bind(genome_id.0)
        .fetch_optional(&mut *conn)
        .await?
        .ok_or_else(|| Error::Corrupt(format!("genome {genome_id} is missing")))?;
    weights_from_blob(&blob)
}

/// The behaviour genomes a salience run's jobs (or a foraging selection round's) carry, fixed
/// when the run started; the run's own behaviour has none.
pub(crate) async fn foraging_inputs_of(conn: &mut Conn, run_id: RunId) -> Result<ForagingInputs> {
    let row = sqlx::query(
        "SELECT wall_seek_genome_id, corner_seek_genome_id, cylinder_seek_genome_id FROM runs \
         WHERE run_id = $1",
    )
    .bind(run_id.0)
    .fetch_one(&mut *conn)
    .await?;
    let genome = |column: &str| -> Result<Option<GenomeId>> {
        Ok(row.try_get::<Option<i64>, _>(column)?.map(GenomeId))
    };
    Ok(ForagingInputs {
        wall_seek: genome("wall_seek_genome_id")?,
        corner_seek: genome("corner_seek_genome_id")?,
        cylinder_seek: genome("cylinder_seek_genome_id")?,
    })
}

async fn create_run_in(
    conn: &mut Conn,
    name: &str,
    params: &RunParams,
    depends_on: &[RunId],
    now: i64,
    fresh: &mut NewJobs,
) -> Result<(RunId, Changes)> {
    params.validate()?;
    if params.behaviour == Behaviour::CylinderSeek {
        return Err(Error::InvalidArgument(
            "cylinder-seek is trained, not evolved: create it with create_trained_run".into(),
        ));
    }
    // A run that waits for its inputs makes its first generation only when the last of them
    // finishes, inside that run's submission: it must be known to succeed now (pure and cheap).
    evo::run::first_generation(&params.plan())
        .map_err(|e| Error::InvalidArgument(format!("invalid run parameters: {e}")))?;
    for &dependency in depends_on {
        let exists: Option<i64> = sqlx::query_scalar("SELECT run_id FROM runs WHERE run_id = $1")
            .bind(dependency.0)
            .fetch_optional(&mut *conn)
            .await?;
        if exists.is_none() {
            return Err(Error::NotFound(format!(
                "run depends on run {dependency}, which does not exist"
            )));
        }
    }
    let run_id = insert_run(&mut *conn, name, params, depends_on, RunState::Waiting, now).await?;
    let mut changes = Changes { runs: vec![run_id] };
    if dependencies_finished(&mut *conn, depends_on).await? {
        start_run(&mut *conn, run_id, now, fresh).await?;
    }
    changes.runs.sort_unstable();
    Ok((run_id, changes))
}

async fn create_trained_run_in(
    conn: &mut Conn,
    name: &str,
    params: &RunParams,
    weights: &[f64],
    now: i64,
    fresh: &mut NewJobs,
) -> Result<(RunId, Changes)> {
    if weights.len() != params.behaviour.genome_length() || weights.iter().any(|w| !w.is_finite()) {
        return Err(Error::InvalidArgument(format!(
            "a trained {} network needs {} finite weights, got {}",
            params.behaviour,
            params.behaviour.genome_length(),
            weights.len()
        )));
    }
    let run_id = insert_run(&mut *conn, name, params, &[], RunState::Finished, now).await?;
    sqlx::query(
        "INSERT INTO generations (run_id, generation, jobs_total, created_unix_ms, \
         completed_unix_ms) VALUES ($1, 0, 0, $2, $3)",
    )
    .bind(run_id.0)
    .bind(now)
    .bind(now)
    .execute(&mut *conn)
    .await?;
    sqlx::query("INSERT INTO genomes (run_id, generation, idx, weights) VALUES ($1, 0, 0, $2)")
        .bind(run_id.0)
        .bind(weights_to_blob(weights))
        .execute(&mut *conn)
        .await?;
    sqlx::query("UPDATE runs SET finished_unix_ms = $1 WHERE run_id = $2")
        .bind(now)
        .bind(run_id.0)
        .execute(&mut *conn)
        .await?;
    let mut changes = Changes { runs: vec![run_id] };
    changes
        .runs
        .extend(start_waiting_runs(&mut *conn, now, fresh).await?);
    Ok((run_id, changes))
}

/// A run's parameters from its row.
pub(crate) fn params_from_row(row: &DbRow) -> Result<RunParams> {
    let behaviour: String = row.try_get("behaviour")?;
    Ok(RunParams {
        behaviour: behaviour_from_text(&behaviour)?,
        population: row.try_get::<i64, _>("population")? as u32,
        generations: row.try_get::<i64, _>("generations")? as u32,
        trials_per_genome: row.try_get::<i64, _>("trials_per_genome")? as u32,
        seed: row.try_get::<i64, _>("seed")? as u64,
        mutation_probability: row.try_get("mutation_probability")?,
        per_gene_mutation_rate: row.try_get("per_gene_mutation_rate")?,
        crossover_probability: row.try_get("crossover_probability")?,
        elites: row.try_get::<i64, _>("elites")? as u32,
        tournament_size: row.try_get::<i64, _>("tournament_size")? as u32,
        target_fitness: row.try_get("target_fitness")?,
        control_steps: row.try_get::<i64, _>("control_steps")? as u32,
        foraging_duration_seconds: row.try_get("foraging_duration_seconds")?,
        initial_range: row.try_get("initial_range")?,
        selection_candidates: row.try_get::<i64, _>("selection_candidates")? as u32,
        selection_trials: row.try_get::<i64, _>("selection_trials")? as u32,
        selection_finalists: row.try_get::<i64, _>("selection_finalists")? as u32,
        selection_final_trials: row.try_get::<i64, _>("selection_final_trials")? as u32,
        selection_in_foraging: row.try_get::<i64, _>("selection_in_foraging")? != 0,
        islands: row.try_get::<i64, _>("islands")? as u32,
    })
}

/// Loads one run's parameters.
pub(crate) async fn load_params(conn: &mut Conn, run_id: RunId) -> Result<RunParams> {
    let row = sqlx::query("SELECT * FROM runs WHERE run_id = $1")
        .bind(run_id.0)
        .fetch_optional(&mut *conn)
        .await?
        .ok_or_else(|| Error::NotFound(format!("no run {run_id}")))?;
    params_from_row(&row)
}
