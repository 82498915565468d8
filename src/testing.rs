//! Helpers shared by the unit tests.

/// Marsaglia's xorshift64 (13, 7, 17) from `seed`: a cheap, fixed stream of
/// test data. Each call returns the next state.
pub(crate) fn xorshift(mut seed: u64) -> impl FnMut() -> u64 {
    move || {
        seed ^= seed << 13;
        seed ^= seed >> 7;
        seed ^= seed << 17;
        seed
    }
}
