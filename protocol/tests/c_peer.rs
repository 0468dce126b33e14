//! The protocol document is enough to write the C side: `c_peer.c` is written from
//! `docs/protocol.md` alone (packed structs, its own CRC); frames cross both ways.

use hexmesh_protocol::*;
use std::io::{Read, Write};
use std::process::{Command, Stdio};

#[test]
fn a_c_peer_written_from_the_document_interoperates() {
    let dir = std::env::temp_dir().join(format!("hexmesh-c-peer-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let exe = dir.join("c_peer");
    let src = concat!(env!("CARGO_MANIFEST_DIR"), "/tests/c_peer.c");
    let cc = std::env::var("CC").unwrap_or_else(|_| "cc".into());
    let built = Command::new(&cc)
        .args(["-std=c11", "-Wall", "-Werror", "-O1", "-o"])
        .arg(&exe)
        .arg(src)
        .status();
    let built = built.unwrap_or_else(|e| panic!("a C compiler ({cc}) is needed: {e}"));
    assert!(built.success(), "c_peer.c does not compile");

    let mut child = Command::new(&exe)
        .stdin(Stdio::piped())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let mut frame = [0u8; STATE_FRAME_LEN];
    child.stdout.take().unwrap().read_exact(&mut frame).unwrap();
    let Ok(Frame::State(s)) = decode(&frame) else {
        panic!("C state frame refused: {:?}", decode(&frame))
    };
    assert_eq!(
        (s.seq, s.robot_time_ns, s.robot_flags, s.missed_commands),
        (123456789012, 987654321, 5, 2)
    );
    assert_eq!(s.imu[0..3], [0.01, 0.02, 0.03]);
    assert_eq!(s.imu[8], 9.81);
    assert_eq!(s.legs[5].q, [2.5, 2.25, 2.0]);
    assert_eq!(s.legs[5].cylinder, [0.0, 0.125, 0.25]);
    assert_eq!(s.legs[5].force, [0.0, 0.0, 5000.0]);
    assert_eq!((s.supply_pressure, s.pump_flow), (12.5e6, 0.0015));

    let mut c = CommandFrame {
        seq: s.seq,
        robot_time_ns: s.robot_time_ns,
        held_mask: 0b100001,
        ..Default::default()
    };
    for (l, leg) in c.legs.iter_mut().enumerate() {
        *leg = [l as f32 * 0.125, -0.5, 1.75];
    }
    let mut out = [0u8; COMMAND_FRAME_LEN];
    encode_command(&c, &mut out);
    child.stdin.take().unwrap().write_all(&out).unwrap();
    let res = child.wait_with_output().unwrap();
    let text = String::from_utf8_lossy(&res.stderr);
    assert!(
        res.status.success(),
        "C side refused the command frame ({:?}): {text}",
        res.status.code()
    );
    assert!(
        text.starts_with("seq 123456789012 held 33 kind 0 0.000 -0.500 1.750 0.125"),
        "{text}"
    );
    assert!(text.trim_end().ends_with("0.625 -0.500 1.750"), "{text}");
}
