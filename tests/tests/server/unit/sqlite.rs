//! The SQLite every binary links: built with the options `.cargo/config.toml` sets.

use sqlx::{Connection, SqliteConnection};

/// SQLite's compile options, as `PRAGMA compile_options` lists them.
async fn compile_options() -> Vec<String> {
    let mut conn = SqliteConnection::connect("sqlite::memory:")
        .await
        .expect("an in-memory database");
    sqlx::query_scalar("PRAGMA compile_options")
        .fetch_all(&mut conn)
        .await
        .expect("the compile options")
}

#[tokio::test]
async fn sqlite_is_built_without_the_extensions_the_store_never_uses() {
    let options = compile_options().await;
    for left_out in [
        "ENABLE_FTS3",
        "ENABLE_FTS3_PARENTHESIS",
        "ENABLE_FTS5",
        "ENABLE_RTREE",
        "ENABLE_DBSTAT_VTAB",
        "SOUNDEX",
    ] {
        assert!(
            !options.iter().any(|option| option == left_out),
            "SQLite was built with {left_out}: LIBSQLITE3_FLAGS did not reach libsqlite3-sys's \
             build ({options:?})"
        );
    }
    // What the store and sqlx rely on is still there.
    for kept in ["ENABLE_STAT4", "ENABLE_COLUMN_METADATA", "THREADSAFE=1"] {
        assert!(
            options.iter().any(|option| option == kept),
            "SQLite was built without {kept} ({options:?})"
        );
    }
}
