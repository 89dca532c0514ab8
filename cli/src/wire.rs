//! Translation between the protocol's enums and evolve's: a behaviour to and from its wire value,
//! and the names printed for wire values. The only place in this crate that maps
//! `evo::Behaviour` to `proto::v1::Behaviour` or back.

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

/// The name printed for a wire behaviour ("unspecified" for unspecified or unknown values).
pub fn behaviour_name(value: i32) -> &'static str {
    behaviour_from_proto(value).map_or("unspecified", Behaviour::name)
}

/// The name printed for a wire run state ("unknown" for unspecified or unknown values).
pub fn run_state_name(value: i32) -> &'static str {
    match pb::RunState::try_from(value) {
        Ok(pb::RunState::Waiting) => "waiting",
        Ok(pb::RunState::Running) => "running",
        Ok(pb::RunState::Finished) => "finished",
        _ => "unknown",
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
