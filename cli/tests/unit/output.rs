//! Tests of `cli/src/output.rs`.

use evolve_cli::testing::write_file;

#[test]
fn a_file_is_replaced_whole_and_nothing_else_is_left_in_its_folder() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("table.csv");
    write_file(&path, "old\n").unwrap();
    write_file(&path, "new\n").unwrap();
    assert_eq!(std::fs::read_to_string(&path).unwrap(), "new\n");
    assert_eq!(std::fs::read_dir(dir.path()).unwrap().count(), 1);
}

#[test]
fn a_missing_folder_is_an_error_that_names_the_file() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("absent").join("table.csv");
    let error = write_file(&path, "x").unwrap_err();
    assert!(format!("{error:#}").contains("table.csv"), "{error:#}");
}
