//! Helpers of the property ("fuzz") tests of the parsers of outside input: the protocol
//! decoder, SLCAN and DBC, the launch and robot files, MCAP review. A dev-dependency only.
//!
//! Runs are repeatable: a fixed seed unless `PROPTEST_RNG_SEED` is set, `cases` unless
//! `PROPTEST_CASES` is (a longer search: `PROPTEST_CASES=100000 cargo test --release fuzz`).
//! Failures proptest finds are written to the crate's `proptest-regressions/` and replayed
//! first on every run: commit them.

use proptest::prelude::*;
use proptest::sample::Index;
use proptest::test_runner::RngSeed;

/// The proptest configuration of a fuzz test: `cases` inputs from a seed of its own (`salt`).
pub fn config(cases: u32, salt: u64) -> ProptestConfig {
    let mut c = ProptestConfig::default();
    if std::env::var_os("PROPTEST_RNG_SEED").is_none() {
        c.rng_seed = RngSeed::Fixed(0x6865_786d_6573_6800 ^ salt);
    }
    if std::env::var_os("PROPTEST_CASES").is_none() {
        c.cases = cases;
    }
    c
}

/// One edit of a text file: where, which, and a byte to use.
pub type Edit = (Index, u8, u8);

/// One to `max` edits.
pub fn edits(max: usize) -> impl Strategy<Value = Vec<Edit>> {
    prop::collection::vec((any::<Index>(), any::<u8>(), any::<u8>()), 1..=max)
}

/// Values a file should not hold, put in place of a word.
const TOKENS: [&str; 12] = [
    "nan",
    "inf",
    "-inf",
    "-1",
    "1e300",
    "0",
    "99999999999999999999",
    "\"",
    "[",
    "]",
    "=",
    "|",
];

/// `text` with the edits applied: lines dropped, doubled, swapped or cut off, a word replaced
/// by a value a file should not hold, a byte inserted.
pub fn mutated(text: &str, edits: &[Edit]) -> String {
    let mut lines: Vec<String> = text.lines().map(String::from).collect();
    for (at, op, byte) in edits {
        if lines.is_empty() {
            break;
        }
        let i = at.index(lines.len());
        let b = *byte as usize;
        match op % 6 {
            0 => {
                lines.remove(i);
            }
            1 => {
                let l = lines[i].clone();
                lines.insert(i, l);
            }
            2 => {
                let mut words: Vec<String> = lines[i].split(' ').map(String::from).collect();
                let w = b % words.len();
                words[w] = TOKENS[b % TOKENS.len()].to_string();
                lines[i] = words.join(" ");
            }
            3 => {
                let c = b % (lines[i].len() + 1);
                let at = (0..=c)
                    .rev()
                    .find(|&k| lines[i].is_char_boundary(k))
                    .unwrap_or(0);
                lines[i].insert(at, char::from(*byte));
            }
            4 => lines.truncate(i),
            _ => {
                let j = b % lines.len();
                lines.swap(i, j);
            }
        }
    }
    lines.join("\n")
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::strategy::ValueTree;
    use proptest::test_runner::TestRunner;

    #[test]
    fn edits_change_the_text_and_the_seed_repeats_them() {
        let text = "a = 1\nb = 2\nc = [3, 4]\n";
        let mut runs = Vec::new();
        for _ in 0..2 {
            let mut r = TestRunner::new(config(1, 7));
            let e = edits(4).new_tree(&mut r).unwrap().current();
            runs.push(mutated(text, &e));
        }
        assert_eq!(runs[0], runs[1], "one seed, one edit");
        let mut r = TestRunner::new(config(1, 7));
        let changed = (0..50)
            .filter(|_| {
                mutated(text, &edits(3).new_tree(&mut r).unwrap().current()) != text.trim_end()
            })
            .count();
        assert!(changed > 40, "{changed} of 50 changed the text");
    }
}
