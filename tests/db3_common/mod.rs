//! Writes `.db3` files with rosbag2's (Humble) schema, for the sqlite3 tests and the reading
//! benchmark (`#[path]`-included by both).

use rusqlite::Connection;
use std::path::Path;
use terramem::log::reader::RawMessage;

/// Writes `msgs` into a `.db3` with rosbag2's (Humble) schema; `compress` each payload.
pub fn write_db3(path: &Path, msgs: &[RawMessage], compress: bool) {
    let conn = Connection::open(path).expect("db");
    conn.execute_batch(
        "CREATE TABLE schema(schema_version INTEGER PRIMARY KEY, ros_distro TEXT NOT NULL);
         INSERT INTO schema VALUES (3, 'humble');
         CREATE TABLE metadata(id INTEGER PRIMARY KEY, metadata_version INTEGER NOT NULL, metadata TEXT NOT NULL);
         CREATE TABLE topics(id INTEGER PRIMARY KEY, name TEXT NOT NULL, type TEXT NOT NULL,
             serialization_format TEXT NOT NULL, offered_qos_profiles TEXT NOT NULL);
         CREATE TABLE messages(id INTEGER PRIMARY KEY, topic_id INTEGER NOT NULL,
             timestamp INTEGER NOT NULL, data BLOB NOT NULL);
         CREATE INDEX timestamp_idx ON messages (timestamp ASC);",
    )
    .expect("schema");
    let mut topics: Vec<String> = Vec::new();
    let tx = conn.unchecked_transaction().expect("tx");
    for m in msgs {
        let name = m.channel.topic.to_string();
        let id = match topics.iter().position(|t| *t == name) {
            Some(i) => i + 1,
            None => {
                topics.push(name.clone());
                tx.execute(
                    "INSERT INTO topics VALUES (?1, ?2, ?3, ?4, '')",
                    rusqlite::params![
                        topics.len() as i64,
                        name,
                        m.channel.schema_name.to_string(),
                        m.channel.message_encoding.to_string()
                    ],
                )
                .expect("topic");
                topics.len()
            }
        };
        let data = if compress {
            zstd::stream::encode_all(&m.data[..], 3).expect("zstd")
        } else {
            m.data.clone()
        };
        tx.execute(
            "INSERT INTO messages (topic_id, timestamp, data) VALUES (?1, ?2, ?3)",
            rusqlite::params![id as i64, m.log_time_ns as i64, data],
        )
        .expect("message");
    }
    tx.commit().expect("commit");
}
