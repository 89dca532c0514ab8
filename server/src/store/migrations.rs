//! The schema's migrations, embedded at build time from `migrations/*.sql` (see `build.rs`), and
//! the sqlx migrator that applies them. Each migration's checksum is sqlx's own (SHA-384 of the
//! file), so a database migrated by any earlier build opens unchanged.

use std::borrow::Cow;

use sqlx::{
    SqlSafeStr,
    migrate::{Migration, MigrationType, Migrator},
};

include!(concat!(env!("OUT_DIR"), "/migrations.rs"));

/// The migrator over every embedded migration, in version order.
pub(super) fn migrator() -> Migrator {
    Migrator::with_migrations(
        MIGRATIONS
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
        let folder = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../migrations");
        let mut files: Vec<_> = std::fs::read_dir(&folder)
            .unwrap()
            .map(|entry| entry.unwrap().path())
            .filter(|path| path.extension().is_some_and(|extension| extension == "sql"))
            .collect();
        files.sort();
        assert_eq!(files.len(), MIGRATIONS.len());
        let mut previous = 0;
        for (path, &(version, description, sql)) in files.iter().zip(MIGRATIONS) {
            assert!(version > previous, "versions increase");
            previous = version;
            assert_eq!(std::fs::read_to_string(path).unwrap(), sql);
            let name = path.file_stem().unwrap().to_str().unwrap();
            assert_eq!(
                name,
                format!("{version:04}_{}", description.replace(' ', "_"))
            );
        }
        assert_eq!(migrator().iter().count(), files.len());
        for (migration, &(_, _, sql)) in migrator().iter().zip(MIGRATIONS) {
            assert_eq!(migration.no_tx, sql.starts_with("-- no-transaction"));
        }
    }
}
