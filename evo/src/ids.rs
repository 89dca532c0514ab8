//! The ids of the coordinator's records: runs, genomes and jobs, each its own type so that one
//! is never passed where another is meant. Plain numbers on the wire and in the database; the
//! store and the wire modules wrap and unwrap them.

use std::fmt;

macro_rules! id {
    ($(#[$doc:meta])* $name:ident) => {
        $(#[$doc])*
        #[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord, Hash)]
        pub struct $name(pub i64);

        impl fmt::Display for $name {
            fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
                fmt::Display::fmt(&self.0, f)
            }
        }
    };
}

id!(
    /// A run's id (`runs.run_id`).
    RunId
);
id!(
    /// A genome's id (`genomes.genome_id`).
    GenomeId
);
id!(
    /// A job's id (`jobs.job_id`).
    JobId
);

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ids_print_as_their_numbers_and_order_as_them() {
        assert_eq!(RunId(7).to_string(), "7");
        assert_eq!(format!("job {}", JobId(-3)), "job -3");
        assert!(GenomeId(2) < GenomeId(10));
    }
}
