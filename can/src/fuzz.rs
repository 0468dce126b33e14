//! Property tests of what comes from outside: SLCAN bytes from an adapter and DBC files
//! (`hexmesh_testkit::config`: a fixed seed); inputs kept by hand in `fuzz-corpus/`.

use crate::dbc::CanDb;
use crate::robot::RobotCan;
use crate::slcan::{encode, parse_line, Decoder, Line, MAX_LINE};
use crate::CanFrame;
use hexmesh_testkit::{config, edits, mutated};
use proptest::prelude::*;

const DLC_LENGTHS: [usize; 16] = [0, 1, 2, 3, 4, 5, 6, 7, 8, 12, 16, 20, 24, 32, 48, 64];

fn frame() -> impl Strategy<Value = CanFrame> {
    (
        any::<bool>(),
        any::<u32>(),
        0..DLC_LENGTHS.len(),
        prop::collection::vec(any::<u8>(), 64),
    )
        .prop_map(|(extended, id, k, data)| {
            let len = DLC_LENGTHS[k];
            let mut f = CanFrame::new(0, &data[..len]);
            f.extended = extended;
            f.id = if extended {
                id & 0x1fff_ffff
            } else {
                id & 0x7ff
            };
            f
        })
}

/// Every frame an SLCAN line decodes to encodes to a line that decodes to the same frame.
fn check_line(l: &Line) -> Result<(), TestCaseError> {
    if let Line::Frame(f) = l {
        let mut out = [0u8; MAX_LINE + 1];
        let n = encode(f, &mut out);
        prop_assert_eq!(out[n - 1], b'\r');
        prop_assert_eq!(parse_line(&out[..n - 1]), Line::Frame(*f));
    }
    Ok(())
}

fn robot_dbc() -> String {
    std::fs::read_to_string(concat!(env!("CARGO_MANIFEST_DIR"), "/../robot.dbc")).unwrap()
}

proptest! {
    #![proptest_config(config(2000, 2))]
    #[test]
    fn any_bytes_from_an_adapter_are_lines_or_garbage(
        chunks in prop::collection::vec(prop::collection::vec(any::<u8>(), 0..40), 0..8),
    ) {
        let mut d = Decoder::default();
        let mut lines = Vec::new();
        for c in &chunks {
            d.feed(c, |l| lines.push(l));
        }
        for l in &lines {
            check_line(l)?;
        }
    }

    #[test]
    fn a_frame_survives_the_line_both_ways(f in frame()) {
        let mut out = [0u8; MAX_LINE + 1];
        let n = encode(&f, &mut out);
        let mut d = Decoder::default();
        let mut lines = Vec::new();
        d.feed(&out[..n], |l| lines.push(l));
        prop_assert_eq!(lines, vec![Line::Frame(f)]);
    }
}

proptest! {
    #![proptest_config(config(300, 3))]
    #[test]
    fn an_edited_dbc_file_is_taken_or_refused_and_decodes_without_panic(
        edits in edits(5),
        frames in prop::collection::vec(frame(), 0..20),
    ) {
        let text = mutated(&robot_dbc(), &edits);
        if let Ok(db) = CanDb::parse(&text, "fuzz.dbc") {
            if let Ok(map) = RobotCan::new(db, "fuzz.dbc") {
                for f in &frames {
                    let _ = map.decode(f);
                }
            }
        }
    }
}

/// Every file of `fuzz-corpus/` (DBC texts) is taken or refused without a panic.
#[test]
fn the_kept_dbc_corpus_is_taken_or_refused() {
    let dir = concat!(env!("CARGO_MANIFEST_DIR"), "/fuzz-corpus");
    let mut n = 0;
    for e in std::fs::read_dir(dir).unwrap() {
        let p = e.unwrap().path();
        let text = String::from_utf8_lossy(&std::fs::read(&p).unwrap()).into_owned();
        if let Ok(db) = CanDb::parse(&text, &p.display().to_string()) {
            let _ = RobotCan::new(db, "corpus");
        }
        n += 1;
    }
    assert!(n >= 3, "{n} files");
}
