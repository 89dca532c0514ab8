//! Unit tests of `evolve_server::wire`.

use evo::Behaviour;
use evolve_server::params::RunParams;
use evolve_server::wire::*;
use proto::v1 as pb;

#[test]
fn behaviours_map_to_the_wire_and_back() {
    for b in Behaviour::ALL {
        assert_eq!(behaviour_from_wire(behaviour(b) as i32).unwrap(), Some(b));
    }
    assert_eq!(behaviour_from_wire(0).unwrap(), None);
    assert!(behaviour_from_wire(99).is_err());
}

#[test]
fn run_parameters_map_to_the_wire_and_back() {
    for b in [
        Behaviour::WallSeek,
        Behaviour::CornerSeek,
        Behaviour::Salience,
    ] {
        let defaults = RunParams::defaults(b);
        assert_eq!(params_from_wire(&params(&defaults)).unwrap(), defaults);
    }
}

#[test]
fn zero_parameters_take_the_defaults_and_negative_rates_are_refused() {
    let wire = pb::RunParameters {
        behaviour: pb::Behaviour::CornerSeek as i32,
        population: 10,
        ..Default::default()
    };
    let params = params_from_wire(&wire).unwrap();
    assert_eq!(params.population, 10);
    assert_eq!(
        params.generations,
        RunParams::defaults(Behaviour::CornerSeek).generations
    );
    let negative = pb::RunParameters {
        mutation_probability: -0.1,
        ..wire
    };
    assert!(
        params_from_wire(&negative)
            .unwrap_err()
            .to_string()
            .contains("mutation_probability")
    );
    let unknown = pb::RunParameters {
        behaviour: 77,
        ..wire
    };
    assert!(
        params_from_wire(&unknown)
            .unwrap_err()
            .to_string()
            .contains("unknown behaviour")
    );
}
