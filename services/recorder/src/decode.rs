//! A recorded message decoded by its channel's encoding: JSON, or protobuf by the schema the
//! file carries (read with prost-reflect), as a serde value, so that readers take the mesh's
//! own types (`RobotState`, ...) whichever way the file encodes them.

use anyhow::{anyhow, Result};
use prost_reflect::{DescriptorPool, DynamicMessage, MessageDescriptor, SerializeOptions};
use serde_json::Value;
use std::collections::HashMap;

/// `f`, a third-party parser on bytes from a file, with a panic of its own turned into `None`
/// (prost-reflect 0.16 indexes out of bounds on some damaged schemas: found by
/// `src/review.rs`'s fuzz test). The panic message is not printed.
fn contained<T>(f: impl FnOnce() -> T) -> Option<T> {
    let hook = std::panic::take_hook();
    std::panic::set_hook(Box::new(|_| {}));
    let r = std::panic::catch_unwind(std::panic::AssertUnwindSafe(f)).ok();
    std::panic::set_hook(hook);
    r
}

#[derive(Default)]
pub struct Decoder {
    /// Per schema id: its message type (`None`: JSON, or a schema that could not be read).
    protobuf: HashMap<u16, Option<MessageDescriptor>>,
}

const OPTIONS: SerializeOptions = SerializeOptions::new()
    .skip_default_fields(false)
    .use_proto_field_name(true)
    .stringify_64_bit_integers(false);

impl Decoder {
    /// The message as a JSON value (protobuf: every field, defaults too, by its proto name).
    pub fn value(&mut self, m: &mcap::Message) -> Result<Value> {
        match m.channel.message_encoding.as_str() {
            "json" => Ok(serde_json::from_slice(&m.data)?),
            "protobuf" => {
                let schema = m
                    .channel
                    .schema
                    .as_ref()
                    .ok_or_else(|| anyhow!("{}: protobuf without a schema", m.channel.topic))?;
                let desc = self
                    .protobuf
                    .entry(schema.id)
                    .or_insert_with(|| {
                        contained(|| DescriptorPool::decode(schema.data.as_ref()).ok())
                            .flatten()?
                            .get_message_by_name(&schema.name)
                    })
                    .clone()
                    .ok_or_else(|| {
                        anyhow!("{}: unreadable schema {}", m.channel.topic, schema.name)
                    })?;
                contained(|| -> Result<Value> {
                    let msg = DynamicMessage::decode(desc, m.data.as_ref())?;
                    Ok(msg.serialize_with_options(serde_json::value::Serializer, &OPTIONS)?)
                })
                .ok_or_else(|| {
                    anyhow!("{}: message the protobuf reader failed on", m.channel.topic)
                })?
            }
            e => Err(anyhow!("{}: unknown message encoding {e}", m.channel.topic)),
        }
    }
}
