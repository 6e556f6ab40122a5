//! Every random draw in the project goes through one seeded generator type.
//! Ground layer: imports nothing of the crate.

use rand::SeedableRng;

/// The project's RNG: xoshiro256++, fast, seedable, and serialisable for checkpoints.
pub type Rng = rand_xoshiro::Xoshiro256PlusPlus;

/// A generator from a `u64` seed.
pub fn seeded(seed: u64) -> Rng {
    Rng::seed_from_u64(seed)
}

/// An independent stream derived from a seed and a purpose tag (so that, e.g., the evaluation
/// states do not depend on how many draws training made).
pub fn stream(seed: u64, tag: &str) -> Rng {
    // FNV-1a over the tag, mixed into the seed.
    let mut h: u64 = 0xcbf2_9ce4_8422_2325;
    for b in tag.bytes() {
        h ^= b as u64;
        h = h.wrapping_mul(0x0000_0100_0000_01b3);
    }
    Rng::seed_from_u64(seed ^ h.rotate_left(17))
}

/// Standard-normal noise.
pub fn fill_normal(rng: &mut Rng, out: &mut [f32]) {
    use rand_distr::{Distribution, StandardNormal};
    for x in out {
        *x = StandardNormal.sample(rng);
    }
}
