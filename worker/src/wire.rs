//! Translation between the protocol's behaviour enum and evolve's, for the worker and for the
//! CLI that links it (the coordinator, which links neither, has its own in `evolve_server::wire`).
//! Only the shapes change here.

use evo::Behaviour;
use proto::v1 as pb;

/// The wire enum of a behaviour.
pub fn behaviour_to_proto(behaviour: Behaviour) -> pb::Behaviour {
    match behaviour {
        Behaviour::WallSeek => pb::Behaviour::WallSeek,
        Behaviour::CornerSeek => pb::Behaviour::CornerSeek,
        Behaviour::CylinderSeek => pb::Behaviour::CylinderSeek,
        Behaviour::Salience => pb::Behaviour::Salience,
    }
}

/// A behaviour from its wire value (`None` for unspecified or unknown values).
pub fn behaviour_from_proto(value: i32) -> Option<Behaviour> {
    match pb::Behaviour::try_from(value).ok()? {
        pb::Behaviour::WallSeek => Some(Behaviour::WallSeek),
        pb::Behaviour::CornerSeek => Some(Behaviour::CornerSeek),
        pb::Behaviour::CylinderSeek => Some(Behaviour::CylinderSeek),
        pb::Behaviour::Salience => Some(Behaviour::Salience),
        pb::Behaviour::Unspecified => None,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn behaviours_map_to_the_wire_and_back() {
        for behaviour in Behaviour::ALL {
            assert_eq!(
                behaviour_from_proto(behaviour_to_proto(behaviour) as i32),
                Some(behaviour)
            );
        }
        assert_eq!(behaviour_from_proto(0), None);
        assert_eq!(behaviour_from_proto(99), None);
    }
}
