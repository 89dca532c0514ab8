//! Seed derivation: every random stream of a run (a generation's operators, a trial's start pose)
//! is a pure function of the run's seed and a path, so a run replays identically whoever
//! evaluates it and in whatever order.

/// SplitMix64's finaliser: a bijective 64-bit mixer.
fn mix(mut z: u64) -> u64 {
    z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
    z ^ (z >> 31)
}

/// Derives a child seed from a parent seed and a path of integers, e.g.
/// `derive_seed(run_seed, &[generation, genome_index, trial])`.
pub fn derive_seed(parent: u64, path: &[u64]) -> u64 {
    path.iter()
        .fold(mix(parent ^ 0x9e37_79b9_7f4a_7c15), |seed, &step| {
            mix(seed
                .wrapping_add(0x9e37_79b9_7f4a_7c15)
                .wrapping_add(mix(step)))
        })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn derivation_is_stable_and_path_sensitive() {
        assert_eq!(derive_seed(7, &[1, 2]), derive_seed(7, &[1, 2]));
        assert_ne!(derive_seed(7, &[1, 2]), derive_seed(7, &[2, 1]));
        assert_ne!(derive_seed(7, &[1]), derive_seed(8, &[1]));
        assert_ne!(derive_seed(7, &[0]), derive_seed(7, &[0, 0]));
    }
}
