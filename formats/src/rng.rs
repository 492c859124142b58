//! The one seeding scheme: every random draw in conemap (simulation, splits,
//! stress perturbations, weight initialisation, batching) comes from a
//! ChaCha8 stream chosen by `(seed, stream)`, so any part can be regenerated
//! alone and the same seed gives the same bytes.

use rand_chacha::ChaCha8Rng;

/// The ChaCha8 generator of `stream` under `seed`.
pub fn rng_for(seed: u64, stream: u64) -> ChaCha8Rng {
    let mut rng = <ChaCha8Rng as rand::SeedableRng>::seed_from_u64(seed);
    rng.set_stream(stream);
    rng
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::RngExt;

    #[test]
    fn streams_are_repeatable_and_distinct() {
        let draw = |seed, stream| rng_for(seed, stream).random::<u64>();
        assert_eq!(draw(7, 1), draw(7, 1));
        assert_ne!(draw(7, 1), draw(7, 2));
        assert_ne!(draw(7, 1), draw(8, 1));
    }
}
