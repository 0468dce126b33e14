//! A fixed ring of samples keyed by cycle: a consumer at cycle n asks for exactly the input
//! for cycle n - d (lockstep determinism), or the newest not after it (realtime).

use crate::Input;

/// Holds the last `N` samples by sequence number; never allocates.
pub struct SeqRing<T: Copy, const N: usize> {
    slots: [Option<(u64, T)>; N],
}

impl<T: Copy, const N: usize> Default for SeqRing<T, N> {
    fn default() -> Self {
        SeqRing { slots: [None; N] }
    }
}

impl<T: Copy, const N: usize> SeqRing<T, N> {
    pub fn insert(&mut self, seq: u64, value: T) {
        self.slots[(seq % N as u64) as usize] = Some((seq, value));
    }

    /// The sample stamped exactly `seq`.
    pub fn exact(&self, seq: u64) -> Option<T> {
        match self.slots[(seq % N as u64) as usize] {
            Some((s, v)) if s == seq => Some(v),
            _ => None,
        }
    }

    /// What a consumer at cycle `seq` finds: the sample of `seq`, else the newest before it.
    pub fn input(&self, seq: u64) -> Input<T> {
        match (self.exact(seq), self.newest_not_after(seq)) {
            (Some(v), _) => Input::Exact(v),
            (None, Some((_, v))) => Input::Stale(v),
            (None, None) => Input::Missing,
        }
    }

    /// The newest sample with sequence <= `seq`, with its sequence.
    pub fn newest_not_after(&self, seq: u64) -> Option<(u64, T)> {
        self.slots
            .iter()
            .flatten()
            .filter(|(s, _)| *s <= seq)
            .max_by_key(|(s, _)| *s)
            .copied()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn exact_and_newest() {
        let mut r: SeqRing<u32, 4> = SeqRing::default();
        for s in 10..16 {
            r.insert(s, s as u32 * 2);
        }
        assert_eq!(r.exact(15), Some(30));
        assert_eq!(r.exact(11), None); // overwritten
        assert_eq!(r.newest_not_after(14), Some((14, 28)));
        assert_eq!(r.newest_not_after(100), Some((15, 30)));
        assert_eq!(r.newest_not_after(5), None);
        assert_eq!(r.input(15), Input::Exact(30));
        assert_eq!(r.input(17), Input::Stale(30));
        assert_eq!(
            r.input(11),
            Input::Missing,
            "overwritten, and nothing older is held"
        );
        assert_eq!(r.input(5), Input::Missing);
    }
}
