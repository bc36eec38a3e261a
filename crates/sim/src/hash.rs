//! A determinism-friendly state hash: 64-bit FNV-1a over the exact bits of the values fed in.
//!
//! Episode hashes compare runs bit for bit (SPEC §2 "Determinism"), so floats are hashed by
//! their IEEE-754 bit patterns (`-0.0` and `0.0` differ, as they would in a replay), never by a
//! rounded text form. FNV-1a is written out here because it is ten lines and its output must not
//! change with a dependency's version.

/// An incremental FNV-1a (64-bit) hasher.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Fnv1a(u64);

impl Default for Fnv1a {
    fn default() -> Self {
        Fnv1a::new()
    }
}

impl Fnv1a {
    const OFFSET: u64 = 0xcbf2_9ce4_8422_2325;
    const PRIME: u64 = 0x0000_0100_0000_01b3;

    /// A hasher in its initial state.
    pub fn new() -> Fnv1a {
        Fnv1a(Self::OFFSET)
    }

    /// Feeds raw bytes.
    pub fn bytes(&mut self, bytes: &[u8]) {
        for &b in bytes {
            self.0 ^= u64::from(b);
            self.0 = self.0.wrapping_mul(Self::PRIME);
        }
    }

    /// Feeds a `u64` (little-endian bytes).
    pub fn u64(&mut self, v: u64) {
        self.bytes(&v.to_le_bytes());
    }

    /// Feeds an `f64` by its bit pattern.
    pub fn f64(&mut self, v: f64) {
        self.u64(v.to_bits());
    }

    /// The hash of everything fed so far.
    pub fn finish(&self) -> u64 {
        self.0
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn matches_the_published_fnv1a_vectors() {
        let mut h = Fnv1a::new();
        assert_eq!(h.finish(), 0xcbf2_9ce4_8422_2325);
        h.bytes(b"a");
        assert_eq!(h.finish(), 0xaf63_dc4c_8601_ec8c);
        let mut h = Fnv1a::new();
        h.bytes(b"foobar");
        assert_eq!(h.finish(), 0x8594_4171_f739_67e8);
    }

    #[test]
    fn floats_hash_by_bits() {
        let hash = |v: f64| {
            let mut h = Fnv1a::new();
            h.f64(v);
            h.finish()
        };
        assert_ne!(hash(0.0), hash(-0.0));
        assert_ne!(hash(1.0), hash(1.0 + f64::EPSILON));
        assert_eq!(hash(0.1 + 0.2), hash(0.1 + 0.2));
    }
}
