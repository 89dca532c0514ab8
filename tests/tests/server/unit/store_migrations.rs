//! Unit tests of `evolve_server::store::migrations`.

use evolve_server::store::migrations::*;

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
