//! Unit tests of `evolve_server::lock`.

use evolve_server::lock::*;

#[test]
fn a_second_lock_is_refused_with_the_holder_and_released_on_drop() {
    let dir = tempfile::tempdir().unwrap();
    let db = dir.path().join("evolve.db");
    let first = DatabaseLock::acquire(&db).unwrap();
    let error = DatabaseLock::acquire(&db).unwrap_err().to_string();
    assert!(error.contains("evolve.db.lock"), "{error}");
    assert!(
        error.contains(&format!("pid {}", std::process::id())),
        "{error}"
    );
    drop(first);
    DatabaseLock::acquire(&db).unwrap();
}
