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
pub(super) fn migrator(migrations: &[(i64, &'static str, &'static str)]) -> Migrator {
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

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_migration_file_is_embedded_in_order_with_its_exact_text() {
        let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../migrations");
        for (folder, migrations) in [
            (root.clone(), MIGRATIONS),
            (root.join("postgres"), POSTGRES_MIGRATIONS),
        ] {
            let mut files: Vec<_> = std::fs::read_dir(&folder)
                .unwrap()
                .map(|entry| entry.unwrap().path())
                .filter(|path| path.extension().is_some_and(|extension| extension == "sql"))
                .collect();
            files.sort();
            assert!(!files.is_empty(), "{}", folder.display());
            assert_eq!(files.len(), migrations.len());
            let mut previous = 0;
            for (path, &(version, description, sql)) in files.iter().zip(migrations) {
                assert!(version > previous, "versions increase");
                previous = version;
                assert_eq!(std::fs::read_to_string(path).unwrap(), sql);
                let name = path.file_stem().unwrap().to_str().unwrap();
                assert_eq!(
                    name,
                    format!("{version:04}_{}", description.replace(' ', "_"))
                );
            }
            assert_eq!(migrator(migrations).iter().count(), files.len());
            for (migration, &(_, _, sql)) in migrator(migrations).iter().zip(migrations) {
                assert_eq!(migration.no_tx, sql.starts_with("-- no-transaction"));
            }
        }
    }
}
