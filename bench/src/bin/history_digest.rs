//! Prints a digest of a coordinator database's history (not a test): every run, generation,
//! genome and job with everything the run engine and the trials decided, and nothing that
//! depends on when or where the work ran, so two databases of the same experiment built from
//! the same seeds give the same digest however many workers evaluated them.
//!
//! ```text
//! cargo run --release -p evolve-bench --bin history_digest -- results/evolve.db [--dump]
//! ```
//!
//! What is left out: every `*_unix_ms` column (times and lease deadlines), lease tokens, worker
//! ids, the `workers` table and the migrations' bookkeeping. Job and genome ids depend on the
//! order in which the runs' generations were written, so every reference to a genome is printed
//! as its place (run, generation, index) and a job is known by its genome's place and its trial.
//! Reals are printed as their bits. Each table's rows are sorted, so the digest does not depend
//! on row ids either. `--dump` prints the rows themselves (to compare two databases with `diff`).

use std::{
    collections::BTreeMap,
    io::{BufWriter, Write},
    path::PathBuf,
};

use anyhow::{Context, Result, bail};
use sha2::{Digest, Sha256};
use sqlx::{
    Column, Row, TypeInfo, ValueRef,
    sqlite::{SqliteConnectOptions, SqlitePoolOptions, SqliteRow},
};

/// A genome's place: (run, generation, index).
type Place = (i64, i64, i64);

#[tokio::main(flavor = "current_thread")]
async fn main() -> Result<()> {
    let mut path = None;
    let mut dump = false;
    for arg in std::env::args().skip(1) {
        match arg.as_str() {
            "--dump" => dump = true,
            "-h" | "--help" => {
                println!("usage: history_digest DATABASE [--dump]");
                return Ok(());
            }
            _ if path.is_none() => path = Some(PathBuf::from(arg)),
            other => {
                bail!("unexpected argument {other:?} (usage: history_digest DATABASE [--dump])")
            }
        }
    }
    let path = path.context("usage: history_digest DATABASE [--dump]")?;
    if !path.is_file() {
        bail!("{} is not a file", path.display());
    }
    let options = SqliteConnectOptions::new().filename(&path).read_only(true);
    let pool = SqlitePoolOptions::new()
        .max_connections(1)
        .connect_with(options)
        .await
        .with_context(|| format!("open {} read-only", path.display()))?;

    let places: BTreeMap<i64, Place> =
        sqlx::query("SELECT genome_id, run_id, generation, idx FROM genomes")
            .fetch_all(&pool)
            .await?
            .iter()
            .map(|row| (row.get(0), (row.get(1), row.get(2), row.get(3))))
            .collect();
    let tables: Vec<String> = sqlx::query_scalar(
        "SELECT name FROM sqlite_master WHERE type = 'table' AND name NOT LIKE 'sqlite_%' \
         AND name NOT IN ('_sqlx_migrations', 'workers') ORDER BY name",
    )
    .fetch_all(&pool)
    .await?;

    let mut out = BufWriter::new(std::io::stdout().lock());
    let mut total = Sha256::new();
    for table in &tables {
        let rows = sqlx::query(sqlx::AssertSqlSafe(format!("SELECT * FROM \"{table}\"")))
            .fetch_all(&pool)
            .await?;
        let mut lines = rows
            .iter()
            .map(|row| line(row, &places))
            .collect::<Result<Vec<_>>>()?;
        lines.sort();
        let mut digest = Sha256::new();
        for line in &lines {
            let text = format!("{table}\t{line}\n");
            digest.update(text.as_bytes());
            total.update(text.as_bytes());
            if dump {
                out.write_all(text.as_bytes())?;
            }
        }
        if !dump {
            let digest = hex(&digest.finalize());
            writeln!(out, "{table:<12} {:>7} rows  {digest}", lines.len())?;
        }
    }
    if !dump {
        writeln!(out, "history      {}", hex(&total.finalize()))?;
    }
    out.flush()?;
    pool.close().await;
    Ok(())
}

/// One row as text: its columns in table order, each `name=value`, without the columns that
/// depend on timing or on which worker ran a job, and with genome ids as places.
fn line(row: &SqliteRow, places: &BTreeMap<i64, Place>) -> Result<String> {
    let mut fields = Vec::new();
    for (index, column) in row.columns().iter().enumerate() {
        let name = column.name();
        if name.ends_with("_unix_ms") || matches!(name, "job_id" | "lease_token" | "worker_id") {
            continue;
        }
        let raw = row.try_get_raw(index)?;
        let value = if raw.is_null() {
            "null".to_owned()
        } else if name == "genome_id" || name.ends_with("_genome_id") || name.starts_with("parent_")
        {
            let id: i64 = row.try_get(index)?;
            match places.get(&id) {
                Some((run, generation, idx)) => format!("({run},{generation},{idx})"),
                None => bail!("{name} {id} names no genome"),
            }
        } else {
            match raw.type_info().name() {
                "INTEGER" => row.try_get::<i64, _>(index)?.to_string(),
                "REAL" => format!("{:016x}", row.try_get::<f64, _>(index)?.to_bits()),
                "TEXT" => format!("{:?}", row.try_get::<String, _>(index)?),
                "BLOB" => hex(&row.try_get::<Vec<u8>, _>(index)?),
                other => bail!("column {name} holds a value of type {other}"),
            }
        };
        fields.push(format!("{name}={value}"));
    }
    Ok(fields.join("\t"))
}

fn hex(bytes: &[u8]) -> String {
    bytes.iter().map(|b| format!("{b:02x}")).collect()
}
