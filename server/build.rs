//! Embeds `migrations/*.sql` (SQLite) and `migrations/postgres/*.sql` (PostgreSQL) in the server:
//! writes `$OUT_DIR/migrations.rs`, the lists of (version, description, SQL) the store's
//! migrators run, in the file-name convention sqlx uses (`0001_initial.sql` is version 1,
//! description "initial").
use std::{
    env,
    fmt::Write,
    fs,
    path::{Path, PathBuf},
};

fn main() {
    let root = PathBuf::from(env::var("CARGO_MANIFEST_DIR").expect("cargo sets it"))
        .join("../migrations")
        .canonicalize()
        .expect("the migrations folder exists beside the server crate");
    let mut code = String::new();
    embed(&mut code, "MIGRATIONS", "migrations/", &root);
    embed(
        &mut code,
        "POSTGRES_MIGRATIONS",
        "migrations/postgres/",
        &root.join("postgres"),
    );
    let out = PathBuf::from(env::var("OUT_DIR").expect("cargo sets it")).join("migrations.rs");
    fs::write(out, code).expect("OUT_DIR is writable");
}

/// Appends the constant `name`: every `.sql` file of `folder`, in version order.
fn embed(code: &mut String, name: &str, shown: &str, folder: &Path) {
    println!("cargo:rerun-if-changed={}", folder.display());
    let mut migrations: Vec<(i64, String, PathBuf)> = fs::read_dir(folder)
        .expect("the migrations folder is readable")
        .map(|entry| entry.expect("a readable folder entry").path())
        .filter(|path| path.extension().is_some_and(|extension| extension == "sql"))
        .map(|path| {
            let stem = path
                .file_stem()
                .and_then(|stem| stem.to_str())
                .expect("a UTF-8 name");
            let (version, name) = stem
                .split_once('_')
                .unwrap_or_else(|| panic!("{}: not VERSION_description.sql", path.display()));
            let version = version
                .parse()
                .unwrap_or_else(|_| panic!("{}: the version is not a number", path.display()));
            println!("cargo:rerun-if-changed={}", path.display());
            (version, name.replace('_', " "), path)
        })
        .collect();
    migrations.sort();
    for pair in migrations.windows(2) {
        assert_ne!(
            pair[0].0, pair[1].0,
            "two migrations have version {}",
            pair[0].0
        );
    }
    writeln!(
        code,
        "/// (version, description, SQL) of every file in {shown}, in order.\n\
         pub const {name}: &[(i64, &str, &str)] = &["
    )
    .expect("writing to a String");
    for (version, description, path) in &migrations {
        writeln!(
            code,
            "    ({version}, {description:?}, include_str!({:?})),",
            path.display().to_string()
        )
        .expect("writing to a String");
    }
    code.push_str("];\n");
}
