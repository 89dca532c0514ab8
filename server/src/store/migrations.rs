//! The schema's migrations, embedded at build time from `migrations/*.sql` (SQLite) and
//! `migrations/postgres/*.sql` (PostgreSQL) (see `build.rs`), and the sqlx migrator that applies
//! them. Each migration's checksum is sqlx's own (SHA-384 of the
//! file), so a database migrated by any earlier build opens unchanged.

use std::borrow::Cow;

use sqlx::{
    SqlSafeStr,
    migrate::{Migration, MigrationType, Migrator},
};

include!(concat!(env!("OUT_DIR"), "/migrations.rs"));

/// The migrator over one engine's embedded migrations, in version order.
pub fn migrator(migrations: &[(i64, &'static str, &'static str)]) -> Migrator {
    Migrator::with_migrations(
        migrations
            .iter()
            .map(|&(version, description, sql)| {
                Migration::new(
                    version,
                    Cow::Borrowed(description),
                    MigrationType::Simple,
                    sql.into_sql_str(),
                    // sqlx's own rule: a file that opens with this line manages its transaction.
                    sql.starts_with("-- no-transaction"),
                )
            })
            .collect(),
    )
}
