//! The recorder's logic: per-topic sequence-gap counting, JSON Schemas for every sample type
//! (Foxglove decodes `json` messages with a `jsonschema` schema), and the MCAP writer set-up.

use schemars::{generate::SchemaSettings, JsonSchema};
use std::collections::BTreeMap;
use std::io::{Seek, Write};

/// Counts samples and sequence gaps of one topic.
#[derive(Debug, Clone, Copy, Default, serde::Serialize)]
pub struct GapCounter {
    pub messages: u64,
    pub gaps: u64,
    pub missing: u64,
    #[serde(skip)]
    last: Option<u64>,
}

impl GapCounter {
    pub fn observe(&mut self, seq: u64) {
        self.messages += 1;
        if let Some(last) = self.last {
            if seq > last + 1 {
                self.gaps += 1;
                self.missing += seq - last - 1;
            }
        }
        self.last = Some(seq);
    }
}

/// A self-contained (inlined) JSON Schema for a sample type.
pub fn schema_of<T: JsonSchema>() -> Vec<u8> {
    let settings = SchemaSettings::draft07().with(|s| s.inline_subschemas = true);
    let schema = settings.into_generator().into_root_schema_for::<T>();
    serde_json::to_vec(&schema).expect("schema serialises")
}

/// An MCAP writer with zstd chunks.
pub fn mcap_writer<W: Write + Seek>(w: W) -> mcap::McapResult<mcap::Writer<W>> {
    mcap::WriteOptions::new()
        .compression(Some(mcap::Compression::Zstd))
        .chunk_size(Some(4 << 20))
        .profile("")
        .library(concat!("hexmesh-recorder ", env!("CARGO_PKG_VERSION")))
        .create(w)
}

/// Run metadata written as the `hexmesh.run` metadata record.
pub fn run_metadata(pairs: &[(&str, String)]) -> mcap::records::Metadata {
    mcap::records::Metadata {
        name: "hexmesh.run".into(),
        metadata: pairs
            .iter()
            .map(|(k, v)| (k.to_string(), v.clone()))
            .collect::<BTreeMap<_, _>>(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn gaps_are_counted() {
        let mut g = GapCounter::default();
        for s in [1, 2, 3, 7, 8, 10] {
            g.observe(s);
        }
        assert_eq!((g.messages, g.gaps, g.missing), (6, 2, 4));
    }

    #[test]
    fn schemas_are_inlined_objects() {
        let s: serde_json::Value =
            serde_json::from_slice(&schema_of::<ipc_types::RobotState>()).unwrap();
        assert_eq!(s["type"], "object");
        assert!(s["properties"]["legs"]["items"]["properties"]["foot_force"].is_object());
        assert!(!String::from_utf8(schema_of::<ipc_types::LegCommand>())
            .unwrap()
            .contains("$ref"));
    }

    #[test]
    fn a_written_file_reads_back() {
        let mut buf = std::io::Cursor::new(Vec::new());
        {
            let mut w = mcap_writer(&mut buf).unwrap();
            let sid = w
                .add_schema(
                    "hexmesh.LegCommand",
                    "jsonschema",
                    &schema_of::<ipc_types::LegCommand>(),
                )
                .unwrap();
            let cid = w.add_channel(sid, "/x", "json", &BTreeMap::new()).unwrap();
            let msg = serde_json::to_vec(&ipc_types::LegCommand::default()).unwrap();
            let h = mcap::records::MessageHeader {
                channel_id: cid,
                sequence: 1,
                log_time: 5,
                publish_time: 5,
            };
            w.write_to_known_channel(&h, &msg).unwrap();
            w.finish().unwrap();
        }
        let bytes = buf.into_inner();
        let n = mcap::MessageStream::new(&bytes).unwrap().count();
        assert_eq!(n, 1);
    }
}
