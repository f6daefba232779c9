//! Writing ROS 2 MCAP files as `ros2 bag record -s mcap` does: profile `ros2`, `cdr`
//! messages with `ros2msg` schemas, zstd chunks. Used by the simulator and by every command
//! that writes an MCAP for Foxglove.

use super::msg::MsgType;
use super::LogError;
use crate::fsio::AtomicFile;
use mcap::records::MessageHeader;
use std::collections::{BTreeMap, HashMap};
use std::path::{Path, PathBuf};

/// A ROS 2 MCAP writer. The file is written atomically ([`AtomicFile`]) and appears under its
/// name only on [`RosWriter::finish`]; dropped unfinished, it leaves nothing behind.
pub struct RosWriter {
    writer: mcap::Writer<AtomicFile>,
    channels: HashMap<String, (u16, u32)>,
    schemas: HashMap<String, u16>,
    path: PathBuf,
}

fn mcap_err(path: &Path, e: mcap::McapError) -> LogError {
    LogError::Mcap {
        path: path.display().to_string(),
        offset: 0,
        messages_read: 0,
        source: e,
    }
}

impl RosWriter {
    pub fn create(path: &Path) -> Result<Self, LogError> {
        let file = AtomicFile::create(path).map_err(|e| LogError::Io {
            path: path.display().to_string(),
            source: e,
        })?;
        let writer = mcap::WriteOptions::new()
            .profile("ros2")
            .library(concat!("terramem ", env!("CARGO_PKG_VERSION")))
            .compression(Some(mcap::Compression::Zstd))
            .compression_level(1)
            .chunk_size(Some(1 << 20))
            .create(file)
            .map_err(|e| mcap_err(path, e))?;
        Ok(Self {
            writer,
            channels: HashMap::new(),
            schemas: HashMap::new(),
            path: path.to_path_buf(),
        })
    }

    fn channel(
        &mut self,
        topic: &str,
        schema_name: &str,
        schema_encoding: &str,
        schema: &[u8],
        message_encoding: &str,
    ) -> Result<u16, LogError> {
        if let Some((id, _)) = self.channels.get(topic) {
            return Ok(*id);
        }
        let schema_id = match self.schemas.get(schema_name) {
            Some(id) => *id,
            None => {
                let id = self
                    .writer
                    .add_schema(schema_name, schema_encoding, schema)
                    .map_err(|e| mcap_err(&self.path, e))?;
                self.schemas.insert(schema_name.to_string(), id);
                id
            }
        };
        let id = self
            .writer
            .add_channel(schema_id, topic, message_encoding, &BTreeMap::new())
            .map_err(|e| mcap_err(&self.path, e))?;
        self.channels.insert(topic.to_string(), (id, 0));
        Ok(id)
    }

    /// Registers a ROS 2 topic.
    pub fn add_topic(&mut self, topic: &str, ty: MsgType) -> Result<(), LogError> {
        let text = ty.schema_text();
        self.channel(topic, ty.schema_name(), "ros2msg", text.as_bytes(), "cdr")
            .map(|_| ())
    }

    /// Registers a JSON topic (Foxglove shows it as text).
    pub fn add_json_topic(&mut self, topic: &str, schema_name: &str) -> Result<(), LogError> {
        self.channel(
            topic,
            schema_name,
            "jsonschema",
            b"{\"type\":\"object\"}",
            "json",
        )
        .map(|_| ())
    }

    /// Writes one message on a registered topic.
    pub fn write(&mut self, topic: &str, t_ns: i64, payload: &[u8]) -> Result<(), LogError> {
        let Some((id, seq)) = self.channels.get_mut(topic) else {
            return Err(LogError::NotADrive {
                path: self.path.display().to_string(),
                why: format!("topic {topic} was written before it was registered"),
            });
        };
        *seq += 1;
        let header = MessageHeader {
            channel_id: *id,
            sequence: *seq,
            log_time: t_ns.max(0) as u64,
            publish_time: t_ns.max(0) as u64,
        };
        self.writer
            .write_to_known_channel(&header, payload)
            .map_err(|e| mcap_err(&self.path, e))
    }

    /// Adds an attachment (such as `robot.toml`).
    pub fn attach(
        &mut self,
        name: &str,
        media_type: &str,
        data: &[u8],
        t_ns: i64,
    ) -> Result<(), LogError> {
        let att = mcap::Attachment {
            log_time: t_ns.max(0) as u64,
            create_time: t_ns.max(0) as u64,
            name: name.to_string(),
            media_type: media_type.to_string(),
            data: std::borrow::Cow::Borrowed(data),
        };
        self.writer
            .attach(&att)
            .map_err(|e| mcap_err(&self.path, e))
    }

    /// Writes the summary, syncs and moves the file into place.
    pub fn finish(mut self) -> Result<PathBuf, LogError> {
        self.writer.finish().map_err(|e| mcap_err(&self.path, e))?;
        let io = |p: &Path, e: std::io::Error| LogError::Io {
            path: p.display().to_string(),
            source: e,
        };
        self.writer
            .into_inner()
            .commit()
            .map_err(|e| io(&self.path, e))
    }
}
