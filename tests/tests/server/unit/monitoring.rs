//! Unit tests of `evolve_server::monitoring`.

use evolve_server::monitoring::*;

#[test]
fn every_rpc_of_the_protocol_has_its_labels() {
    let methods = known_methods();
    assert_eq!(
        methods["/evolve.v1.WorkerService/LeaseJobs"],
        ("evolve.v1.WorkerService".to_owned(), "LeaseJobs".to_owned())
    );
    assert!(methods.contains_key("/evolve.v1.UserService/GetStatus"));
    assert!(!methods.contains_key("/evolve.v1.WorkerService/MadeUp"));
}
