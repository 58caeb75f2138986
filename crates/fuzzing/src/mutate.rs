//! A small deterministic byte mutator (no coverage guidance): the stable-Rust smoke run of the
//! fuzz targets and the mutated-bag and mutated-table tests of the `slipmap` binary use it. The
//! operations are the classic ones of mutational fuzzers: bit flips, interesting bytes,
//! integers (0, -1, 2^31, lengths near the buffer) and floats (NaN, infinities, 1e300), range
//! deletion, duplication and insertion, truncation, and splicing with another input. This file has no dependencies so that tests of
//! other packages can include it by path.

/// A splitmix64 generator: deterministic by seed.
#[derive(Debug, Clone)]
pub struct Rng(u64);

impl Rng {
    /// A generator from `seed`.
    pub fn new(seed: u64) -> Self {
        Self(seed ^ 0x9e37_79b9_7f4a_7c15)
    }

    /// The next 64 random bits.
    pub fn next_u64(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9e37_79b9_7f4a_7c15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
        z ^ (z >> 31)
    }

    /// A uniform index in `0..n` (0 when `n` is 0).
    pub fn below(&mut self, n: usize) -> usize {
        if n == 0 {
            0
        } else {
            (self.next_u64() % n as u64) as usize
        }
    }
}

const INTERESTING_U32: [u32; 9] = [
    0,
    1,
    0x7f,
    0xff,
    0xffff,
    0x7fff_ffff,
    0x8000_0000,
    0xffff_fffe,
    0xffff_ffff,
];

/// One mutation of `data` (which may come back empty); `other` is a second input to splice from.
pub fn mutate_once(data: &mut Vec<u8>, other: &[u8], rng: &mut Rng) {
    let n = data.len();
    match rng.below(10) {
        0 if n > 0 => {
            let i = rng.below(n);
            data[i] ^= 1 << rng.below(8);
        }
        1 if n > 0 => {
            let i = rng.below(n);
            data[i] = [0u8, 0xff, 0x7f, 0x80, b'\n', b',', b':', b'-'][rng.below(8)];
        }
        2 if n >= 4 => {
            let i = rng.below(n - 3);
            let v = INTERESTING_U32[rng.below(INTERESTING_U32.len())];
            data[i..i + 4].copy_from_slice(&v.to_le_bytes());
        }
        3 if n >= 8 => {
            let i = rng.below(n - 7);
            let v = [
                0u64,
                u64::MAX,
                1 << 40,
                n as u64 * 2,
                (n as u64).wrapping_sub(1),
            ][rng.below(5)];
            data[i..i + 8].copy_from_slice(&v.to_le_bytes());
        }
        4 if n > 0 => {
            let i = rng.below(n);
            let len = 1 + rng.below((n - i).min(64));
            data.drain(i..i + len);
        }
        5 if n > 0 => {
            let i = rng.below(n);
            let len = 1 + rng.below((n - i).min(64));
            let copy: Vec<u8> = data[i..i + len].to_vec();
            let at = rng.below(n + 1);
            data.splice(at..at, copy);
        }
        6 => {
            let at = rng.below(n + 1);
            let len = 1 + rng.below(16);
            let bytes: Vec<u8> = (0..len).map(|_| rng.next_u64() as u8).collect();
            data.splice(at..at, bytes);
        }
        7 if n > 0 => data.truncate(rng.below(n)),
        8 if n >= 8 => {
            // a float field gone bad: NaN, infinities, huge, denormal or zero
            let i = rng.below(n - 7);
            let v = [
                f64::NAN,
                f64::INFINITY,
                f64::NEG_INFINITY,
                1e300,
                -1e300,
                5e-324,
                0.0,
            ][rng.below(7)];
            data[i..i + 8].copy_from_slice(&v.to_le_bytes());
        }
        _ if !other.is_empty() => {
            let i = rng.below(other.len());
            let len = 1 + rng.below((other.len() - i).min(256));
            let at = rng.below(n + 1);
            let end = (at + len).min(n);
            data.splice(at..end, other[i..i + len].iter().copied());
        }
        _ => data.push(rng.next_u64() as u8),
    }
}

/// `data` after 1 to `max_ops` random mutations.
pub fn mutated(data: &[u8], other: &[u8], max_ops: usize, rng: &mut Rng) -> Vec<u8> {
    let mut out = data.to_vec();
    for _ in 0..1 + rng.below(max_ops.max(1)) {
        mutate_once(&mut out, other, rng);
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_same_seed_gives_the_same_mutants_and_they_differ_from_the_input() {
        let input: Vec<u8> = (0..200).map(|i| i as u8).collect();
        let run = |seed| {
            let mut rng = Rng::new(seed);
            (0..50)
                .map(|_| mutated(&input, b"other input", 4, &mut rng))
                .collect::<Vec<_>>()
        };
        assert_eq!(run(5), run(5));
        assert_ne!(run(5), run(6));
        let changed = run(5).iter().filter(|m| **m != input).count();
        assert!(
            changed >= 45,
            "{changed} of 50 mutants differ from the input"
        );
    }
}
