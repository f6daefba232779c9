//! rosbag2's sqlite3 storage (`.db3`, the default of ROS 2 up to Humble): a `topics` table
//! (id, name, type, serialization_format, ...) and a `messages` table (id, topic_id,
//! timestamp, data), read in log-time order in pages of [`PAGE`] rows (keyset pagination on
//! `(timestamp, id)`, which the `timestamp_idx` index rosbag2 creates serves), so memory stays
//! flat however large the file. With `compression_mode: MESSAGE` each payload is a zstd frame;
//! with `FILE` the whole `.db3` was compressed (`NAME.db3.zstd`) and is unpacked into a
//! temporary file first.

use super::reader::{ChannelInfo, DecodeEvent, RawMessage, Source};
use super::LogError;
use rusqlite::{Connection, OpenFlags};
use std::collections::{HashMap, VecDeque};
use std::path::{Path, PathBuf};
use std::sync::Arc;

/// Rows read per query.
const PAGE: usize = 512;

/// How the messages of a bag are compressed (rosbag2's `compression_mode`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, serde::Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Compression {
    #[default]
    None,
    /// Each message's payload is a zstd frame.
    Message,
    /// Each storage file is zstd-compressed as a whole.
    File,
}

/// One `.db3` file, read message by message in log-time order.
pub struct Db3Reader {
    source: Source,
    /// The path sqlite opened (the unpacked temporary file for `File` compression).
    conn: Connection,
    channels: HashMap<i64, Arc<ChannelInfo>>,
    compression: Compression,
    file_index: usize,
    page: VecDeque<RawMessage>,
    /// The key of the last row read: `(timestamp, id)`.
    last: Option<(i64, i64)>,
    done: bool,
    messages: u64,
    /// Held so the unpacked file lives as long as the reader.
    _unpacked: Option<tempfile::TempPath>,
}

fn db_err(path: &Path, e: rusqlite::Error) -> LogError {
    LogError::Storage {
        path: path.display().to_string(),
        why: format!("{e}: is it a rosbag2 sqlite3 file (.db3)? A file still being recorded, or one cut short, may need `ros2 bag reindex`"),
    }
}

/// Unpacks a zstd-compressed storage file into a temporary file beside nothing else.
fn unpack(path: &Path) -> Result<tempfile::TempPath, LogError> {
    let io = |e: std::io::Error| LogError::Io {
        path: path.display().to_string(),
        source: e,
    };
    let input = std::fs::File::open(path).map_err(io)?;
    let mut tmp = tempfile::NamedTempFile::new().map_err(io)?;
    zstd::stream::copy_decode(input, tmp.as_file_mut()).map_err(|e| LogError::Storage {
        path: path.display().to_string(),
        why: format!("cannot unpack the zstd-compressed file: {e}"),
    })?;
    Ok(tmp.into_temp_path())
}

impl Db3Reader {
    /// Opens `path` (read-only). With [`Compression::File`] the file is unpacked first.
    pub fn open(
        path: &Path,
        file_index: usize,
        compression: Compression,
    ) -> Result<Self, LogError> {
        let (unpacked, db_path): (Option<tempfile::TempPath>, PathBuf) =
            if compression == Compression::File {
                let t = unpack(path)?;
                let p = t.to_path_buf();
                (Some(t), p)
            } else {
                (None, path.to_path_buf())
            };
        if !db_path.is_file() {
            return Err(LogError::Io {
                path: path.display().to_string(),
                source: std::io::Error::new(std::io::ErrorKind::NotFound, "no such file"),
            });
        }
        let conn = Connection::open_with_flags(
            &db_path,
            OpenFlags::SQLITE_OPEN_READ_ONLY | OpenFlags::SQLITE_OPEN_NO_MUTEX,
        )
        .map_err(|e| db_err(path, e))?;
        let mut channels = HashMap::new();
        {
            let mut st = conn
                .prepare("SELECT id, name, type, serialization_format FROM topics")
                .map_err(|e| db_err(path, e))?;
            let rows = st
                .query_map([], |r| {
                    Ok((
                        r.get::<_, i64>(0)?,
                        r.get::<_, String>(1)?,
                        r.get::<_, String>(2)?,
                        r.get::<_, String>(3)?,
                    ))
                })
                .map_err(|e| db_err(path, e))?;
            for row in rows {
                let (id, name, ty, fmt) = row.map_err(|e| db_err(path, e))?;
                channels.insert(
                    id,
                    Arc::new(ChannelInfo {
                        topic: name.into(),
                        message_encoding: fmt.into(),
                        schema_name: ty.into(),
                        schema_encoding: "ros2msg".into(),
                    }),
                );
            }
        }
        Ok(Self {
            source: Source::File(path.to_path_buf()),
            conn,
            channels,
            compression,
            file_index,
            page: VecDeque::with_capacity(PAGE),
            last: None,
            done: false,
            messages: 0,
            _unpacked: unpacked,
        })
    }

    pub fn source(&self) -> &Source {
        &self.source
    }

    fn path(&self) -> PathBuf {
        match &self.source {
            Source::File(p) => p.clone(),
            Source::Stdin => PathBuf::from("-"),
        }
    }

    /// Reads the next page of rows into `self.page`.
    fn fill(&mut self) -> Result<(), LogError> {
        let path = self.path();
        let (t, id) = self.last.unwrap_or((i64::MIN, i64::MIN));
        let mut st = self
            .conn
            .prepare_cached(
                "SELECT id, topic_id, timestamp, data FROM messages \
                 WHERE timestamp > ?1 OR (timestamp = ?1 AND id > ?2) \
                 ORDER BY timestamp, id LIMIT ?3",
            )
            .map_err(|e| db_err(&path, e))?;
        let mut rows = st
            .query(rusqlite::params![t, id, PAGE as i64])
            .map_err(|e| db_err(&path, e))?;
        let mut n = 0usize;
        while let Some(r) = rows.next().map_err(|e| db_err(&path, e))? {
            n += 1;
            let id: i64 = r.get(0).map_err(|e| db_err(&path, e))?;
            let topic_id: i64 = r.get(1).map_err(|e| db_err(&path, e))?;
            let stamp: i64 = r.get(2).map_err(|e| db_err(&path, e))?;
            let data: Vec<u8> = r.get(3).map_err(|e| db_err(&path, e))?;
            self.last = Some((stamp, id));
            let Some(channel) = self.channels.get(&topic_id) else {
                return Err(LogError::Storage {
                    path: path.display().to_string(),
                    why: format!(
                        "message {id} refers to topic {topic_id}, which the topics table lacks: the file is damaged"
                    ),
                });
            };
            if stamp < 0 {
                return Err(LogError::Storage {
                    path: path.display().to_string(),
                    why: format!("message {id} has a negative timestamp {stamp}"),
                });
            }
            let data = if self.compression == Compression::Message {
                zstd::stream::decode_all(&data[..]).map_err(|e| LogError::Storage {
                    path: path.display().to_string(),
                    why: format!(
                        "message {id} on {}: cannot unpack its zstd payload ({e}); metadata.yaml says compression_mode MESSAGE",
                        channel.topic
                    ),
                })?
            } else {
                data
            };
            self.messages += 1;
            self.page.push_back(RawMessage {
                channel: channel.clone(),
                log_time_ns: stamp as u64,
                data,
                file_index: self.file_index,
                offset: self.messages,
            });
        }
        if n < PAGE {
            self.done = true;
        }
        Ok(())
    }

    /// The next message; `Ok(None)` at the end.
    pub fn next_event(&mut self) -> Result<Option<DecodeEvent>, LogError> {
        if self.page.is_empty() && !self.done {
            self.fill()?;
        }
        Ok(self.page.pop_front().map(DecodeEvent::Message))
    }
}
