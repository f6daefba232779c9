//! Reading MCAP bytes: a sans-io decoder on top of `mcap::sans_io::LinearReader` that does no
//! I/O of its own, and thin drivers that feed it from a file, a pipe, a file still being
//! written, or every file of a rosbag2 folder merged in log-time order.

use mcap::records::{op, Record};
use mcap::sans_io::{LinearReadEvent, LinearReader, LinearReaderOptions};
use mcap::McapError;
use std::collections::HashMap;
use std::io::Read;
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::time::{Duration, Instant};

use super::LogError;

/// No single record may claim more than this: a hostile length is refused, not allocated.
pub const RECORD_LENGTH_LIMIT: usize = 512 << 20;

/// A channel as declared in the log.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct ChannelInfo {
    pub topic: Arc<str>,
    pub message_encoding: Arc<str>,
    pub schema_name: Arc<str>,
    pub schema_encoding: Arc<str>,
}

/// One message as stored in the log, payload not yet decoded.
#[derive(Debug, Clone)]
pub struct RawMessage {
    pub channel: Arc<ChannelInfo>,
    pub log_time_ns: u64,
    /// The CDR payload.
    pub data: Vec<u8>,
    /// Which input file (for a rosbag2 folder).
    pub file_index: usize,
    /// Bytes of the input consumed when this message came out (an upper bound on its offset).
    pub offset: u64,
}

/// What the decoder yields.
#[derive(Debug)]
pub enum DecodeEvent {
    /// Feed at least this many bytes (a hint) with [`McapDecoder::insert`].
    NeedData(usize),
    Message(RawMessage),
    Attachment {
        name: String,
        data: Vec<u8>,
    },
}

/// A sans-io MCAP decoder: the caller feeds bytes, it yields messages and attachments.
pub struct McapDecoder {
    reader: LinearReader,
    schemas: HashMap<u16, (Arc<str>, Arc<str>)>,
    channels: HashMap<u16, Arc<ChannelInfo>>,
    fed: u64,
    past_data_end: bool,
    file_index: usize,
}

impl McapDecoder {
    /// A decoder that checks each chunk's CRC before it yields any of the chunk's records, so
    /// that a corrupt chunk passes on nothing. A chunk cut short (a truncated file) therefore
    /// yields nothing either: see [`McapDecoder::streaming`].
    pub fn new(file_index: usize) -> Self {
        Self::with_options(
            file_index,
            LinearReaderOptions::default().with_prevalidate_chunk_crcs(true),
        )
    }

    /// A decoder that yields a chunk's records as it decompresses them and checks the CRC at
    /// the chunk's end: the records of a chunk cut short come out, but so would a corrupt
    /// chunk's, before its error. [`StreamReader`] uses it only to recover the cut chunk of a
    /// truncated file.
    pub fn streaming(file_index: usize) -> Self {
        Self::with_options(
            file_index,
            LinearReaderOptions::default().with_validate_chunk_crcs(true),
        )
    }

    fn with_options(file_index: usize, options: LinearReaderOptions) -> Self {
        let options = options.with_record_length_limit(RECORD_LENGTH_LIMIT);
        Self {
            reader: LinearReader::new_with_options(options),
            schemas: HashMap::new(),
            channels: HashMap::new(),
            fed: 0,
            past_data_end: false,
            file_index,
        }
    }

    /// Bytes fed so far.
    pub fn bytes_fed(&self) -> u64 {
        self.fed
    }

    /// A buffer to fill with up to `n` bytes.
    pub fn insert(&mut self, n: usize) -> &mut [u8] {
        self.reader.insert(n)
    }

    /// Reports how many bytes were written into the last buffer (0 = end of input).
    pub fn notify_read(&mut self, n: usize) {
        self.fed += n as u64;
        self.reader.notify_read(n);
    }

    /// The next event; `Ok(None)` at the end of the log.
    pub fn next_event(&mut self) -> Result<Option<DecodeEvent>, McapError> {
        loop {
            let Some(event) = self.reader.next_event() else {
                return Ok(None);
            };
            match event? {
                LinearReadEvent::ReadRequest(n) => return Ok(Some(DecodeEvent::NeedData(n))),
                LinearReadEvent::Record { opcode, data } => {
                    if opcode == op::DATA_END {
                        self.past_data_end = true;
                        continue;
                    }
                    if self.past_data_end {
                        continue; // the summary repeats what we have seen
                    }
                    if !super::mcap_bounds::lengths_fit(opcode, data) {
                        return Err(McapError::UnexpectedEoc);
                    }
                    match mcap::parse_record(opcode, data)? {
                        Record::Schema { header, data: _ } => {
                            self.schemas
                                .insert(header.id, (header.name.into(), header.encoding.into()));
                        }
                        Record::Channel(ch) => {
                            let (schema_name, schema_encoding) = self
                                .schemas
                                .get(&ch.schema_id)
                                .cloned()
                                .unwrap_or_else(|| ("".into(), "".into()));
                            self.channels.insert(
                                ch.id,
                                Arc::new(ChannelInfo {
                                    topic: ch.topic.into(),
                                    message_encoding: ch.message_encoding.into(),
                                    schema_name,
                                    schema_encoding,
                                }),
                            );
                        }
                        Record::Message { header, data } => {
                            let channel = self.channels.get(&header.channel_id).cloned().ok_or(
                                McapError::UnknownChannel(header.sequence, header.channel_id),
                            )?;
                            return Ok(Some(DecodeEvent::Message(RawMessage {
                                channel,
                                log_time_ns: header.log_time,
                                data: data.into_owned(),
                                file_index: self.file_index,
                                offset: self.fed,
                            })));
                        }
                        Record::Attachment { header, data, .. } => {
                            return Ok(Some(DecodeEvent::Attachment {
                                name: header.name,
                                data: data.into_owned(),
                            }));
                        }
                        _ => {}
                    }
                }
            }
        }
    }
}

/// Where log bytes come from.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Source {
    File(PathBuf),
    Stdin,
}

impl std::fmt::Display for Source {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Source::File(p) => write!(f, "{}", p.display()),
            Source::Stdin => write!(f, "<stdin>"),
        }
    }
}

/// How to read.
#[derive(Debug, Clone, Copy, Default)]
pub struct ReadOptions {
    /// Keep waiting at the end of the file for more bytes (a log still being written).
    pub follow: bool,
    /// With `follow`, give up after this long without new bytes (default 10 s).
    pub follow_idle: Option<Duration>,
}

/// Drives an [`McapDecoder`] from a blocking reader.
///
/// Chunks are CRC-checked before any of their messages come out. When a file ends inside a
/// chunk (a recording cut short), the file is read again with a [`McapDecoder::streaming`]
/// decoder, which skips what was already yielded and passes on the cut chunk's messages up to
/// the break: they cannot be checked (the CRC is never reached), but they are not lost. The
/// second read costs once what reading the file costs (decompression and record parsing,
/// about 1 GiB/s here; messages are not decoded). From stdin the cut chunk cannot be read
/// again, and its messages are dropped with the error.
pub struct StreamReader {
    source: Source,
    input: Box<dyn Read + Send>,
    decoder: McapDecoder,
    options: ReadOptions,
    file_index: usize,
    done: bool,
    messages: u64,
    /// Events (messages and attachments) yielded so far.
    yielded: u64,
    /// Reading the file again to recover its cut chunk: events still to skip.
    recovering: Option<u64>,
}

impl StreamReader {
    pub fn open(source: Source, file_index: usize, options: ReadOptions) -> Result<Self, LogError> {
        let input: Box<dyn Read + Send> = match &source {
            Source::File(p) => Box::new(std::fs::File::open(p).map_err(|e| LogError::Io {
                path: p.display().to_string(),
                source: e,
            })?),
            Source::Stdin => Box::new(std::io::stdin()),
        };
        Ok(Self::from_reader(source, input, file_index, options))
    }

    pub fn from_reader(
        source: Source,
        input: Box<dyn Read + Send>,
        file_index: usize,
        options: ReadOptions,
    ) -> Self {
        Self {
            source,
            input,
            decoder: McapDecoder::new(file_index),
            options,
            file_index,
            done: false,
            messages: 0,
            yielded: 0,
            recovering: None,
        }
    }

    /// After `error`: when a file ended inside a chunk, starts reading it again from the top
    /// with a streaming decoder (see the type's docs). True when the recovery started.
    fn start_recovery(&mut self, error: &McapError) -> bool {
        if !matches!(error, McapError::UnexpectedEof) || self.recovering.is_some() {
            return false;
        }
        let Source::File(path) = &self.source else {
            return false;
        };
        let Ok(file) = std::fs::File::open(path) else {
            return false;
        };
        tracing::debug!(
            "{}: the file ends inside a chunk; reading it again to recover that chunk's messages",
            path.display()
        );
        self.input = Box::new(file);
        self.decoder = McapDecoder::streaming(self.file_index);
        self.recovering = Some(self.yielded);
        true
    }

    pub fn source(&self) -> &Source {
        &self.source
    }

    /// The next message or attachment; `Ok(None)` at the end.
    pub fn next_event(&mut self) -> Result<Option<DecodeEvent>, LogError> {
        if self.done {
            return Ok(None);
        }
        let mut idle_since: Option<Instant> = None;
        loop {
            let event = match self.decoder.next_event() {
                Ok(e) => e,
                Err(e) => {
                    if self.start_recovery(&e) {
                        continue;
                    }
                    self.done = true;
                    return Err(LogError::Mcap {
                        path: self.source.to_string(),
                        offset: self.decoder.bytes_fed(),
                        messages_read: self.messages,
                        source: e,
                    });
                }
            };
            match event {
                None => {
                    self.done = true;
                    return Ok(None);
                }
                Some(DecodeEvent::NeedData(n)) => {
                    let buf = self.decoder.insert(n.clamp(4096, 1 << 22));
                    let got = match self.input.read(buf) {
                        Ok(got) => got,
                        Err(e) if e.kind() == std::io::ErrorKind::Interrupted => 0,
                        Err(e) => {
                            self.done = true;
                            return Err(LogError::Io {
                                path: self.source.to_string(),
                                source: e,
                            });
                        }
                    };
                    if got == 0 && self.options.follow {
                        let since = *idle_since.get_or_insert_with(Instant::now);
                        let limit = self.options.follow_idle.unwrap_or(Duration::from_secs(10));
                        if since.elapsed() < limit {
                            // No notify: a 0 would tell the decoder the log has ended.
                            std::thread::sleep(Duration::from_millis(50));
                            continue;
                        }
                    }
                    idle_since = None;
                    self.decoder.notify_read(got);
                }
                Some(e) => {
                    if let Some(skip) = self.recovering.as_mut().filter(|n| **n > 0) {
                        *skip -= 1; // yielded before the break was found
                        continue;
                    }
                    self.yielded += 1;
                    if matches!(e, DecodeEvent::Message(_)) {
                        self.messages += 1;
                    }
                    return Ok(Some(e));
                }
            }
        }
    }
}

/// rosbag2's storage plugins this crate reads.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Storage {
    Mcap,
    Sqlite3,
}

impl Storage {
    /// The storage of a file, by its name (`.mcap`, `.db3`, `.db3.zstd`).
    pub fn of_file(p: &Path) -> Option<Storage> {
        let name = p.file_name()?.to_string_lossy().to_ascii_lowercase();
        if name.ends_with(".mcap") || name.ends_with(".mcap.zstd") {
            Some(Storage::Mcap)
        } else if name.ends_with(".db3") || name.ends_with(".db3.zstd") {
            Some(Storage::Sqlite3)
        } else {
            None
        }
    }
}

/// What a rosbag2 folder (or a bare storage file) holds.
#[derive(Debug, Clone, PartialEq)]
pub struct Bag {
    /// The storage files, in the order `metadata.yaml` lists them (time order for a split
    /// bag), or by name.
    pub files: Vec<PathBuf>,
    pub storage: Storage,
    pub compression: super::db3::Compression,
    /// `metadata.yaml`'s `version`, when there is one.
    pub version: Option<u32>,
}

/// A `key: value` line of `metadata.yaml`, unquoted (the first one).
fn metadata_value<'a>(text: &'a str, key: &str) -> Option<&'a str> {
    text.lines()
        .filter_map(|l| l.trim().strip_prefix(key)?.strip_prefix(':'))
        .map(|v| v.trim().trim_matches(['"', '\'']))
        .next()
}

/// The rosbag2 metadata versions this crate reads (ROS 2 Foxy to Jazzy).
pub const METADATA_VERSIONS: std::ops::RangeInclusive<u32> = 4..=9;

/// Reads a rosbag2 folder's `metadata.yaml`: the storage files (in its order, or by name when
/// it lists none), the storage plugin (its `storage_identifier`, else the files' names) and
/// the compression (`compression_mode` FILE or MESSAGE with `compression_format` zstd).
pub fn rosbag2_folder(dir: &Path) -> Result<Bag, LogError> {
    use super::db3::Compression;
    let meta = dir.join("metadata.yaml");
    let not_a_drive = |why: String| LogError::NotADrive {
        path: dir.display().to_string(),
        why,
    };
    let io = |e: std::io::Error| LogError::Io {
        path: dir.display().to_string(),
        source: e,
    };
    let text = std::fs::read_to_string(&meta).map_err(|_| {
        not_a_drive("a folder counts as a drive only when it is a rosbag2 folder with a metadata.yaml beside its storage files (.mcap or .db3)".into())
    })?;
    let version = metadata_value(&text, "version").and_then(|v| v.parse::<u32>().ok());
    if let Some(v) = version.filter(|v| !METADATA_VERSIONS.contains(v)) {
        return Err(not_a_drive(format!(
            "metadata.yaml has version {v}; versions {}..={} are read (ROS 2 Foxy to Jazzy)",
            METADATA_VERSIONS.start(),
            METADATA_VERSIONS.end()
        )));
    }
    let compression = match metadata_value(&text, "compression_mode").map(str::to_ascii_uppercase) {
        None => Compression::None,
        Some(m) if m.is_empty() || m == "NONE" => Compression::None,
        Some(m) => {
            let format = metadata_value(&text, "compression_format").unwrap_or("");
            if !format.eq_ignore_ascii_case("zstd") {
                return Err(not_a_drive(format!(
                    "metadata.yaml says compression_format `{format}`: only zstd is read; decompress with `ros2 bag convert`"
                )));
            }
            match m.as_str() {
                "MESSAGE" => Compression::Message,
                "FILE" => Compression::File,
                other => {
                    return Err(not_a_drive(format!(
                        "metadata.yaml says compression_mode `{other}`: FILE or MESSAGE are read"
                    )))
                }
            }
        }
    };
    let declared = metadata_value(&text, "storage_identifier").map(str::to_ascii_lowercase);
    let listed: Vec<PathBuf> = metadata_files(&text)
        .into_iter()
        .map(|l| dir.join(l))
        .collect();
    let mut files = if listed.is_empty() {
        let mut found: Vec<PathBuf> = std::fs::read_dir(dir)
            .map_err(io)?
            .filter_map(Result::ok)
            .map(|e| e.path())
            .filter(|p| Storage::of_file(p).is_some())
            .collect();
        found.sort();
        found
    } else {
        listed
    };
    let mut seen = std::collections::HashSet::new();
    files.retain(|f| seen.insert(f.clone()));
    let storage = match declared.as_deref() {
        Some("mcap") => Storage::Mcap,
        Some("sqlite3") => Storage::Sqlite3,
        Some(other) => {
            return Err(not_a_drive(format!(
                "metadata.yaml says storage_identifier `{other}`: mcap and sqlite3 are read"
            )))
        }
        None => match files.first().and_then(|f| Storage::of_file(f)) {
            Some(s) => s,
            None => {
                return Err(not_a_drive(
                    "the rosbag2 folder holds no .mcap or .db3 file".into(),
                ))
            }
        },
    };
    files.retain(|f| Storage::of_file(f) == Some(storage));
    if files.is_empty() {
        return Err(not_a_drive(format!(
            "the rosbag2 folder holds no {} file",
            match storage {
                Storage::Mcap => ".mcap",
                Storage::Sqlite3 => ".db3",
            }
        )));
    }
    if storage == Storage::Mcap && compression == Compression::Message {
        return Err(not_a_drive(
            "compression_mode MESSAGE with MCAP storage is not read: MCAP compresses its own chunks; convert with `ros2 bag convert`".into(),
        ));
    }
    if storage == Storage::Mcap && compression == Compression::File {
        return Err(not_a_drive(
            "compression_mode FILE with MCAP storage is not read; decompress the .mcap.zstd files with `zstd -d`".into(),
        ));
    }
    Ok(Bag {
        files,
        storage,
        compression,
        version,
    })
}

/// One input of a drive: an MCAP stream or a rosbag2 sqlite3 file.
pub enum Input {
    Mcap(Box<StreamReader>),
    Db3(Box<super::db3::Db3Reader>),
}

impl Input {
    pub fn source(&self) -> &Source {
        match self {
            Input::Mcap(r) => r.source(),
            Input::Db3(r) => r.source(),
        }
    }

    /// The next message or attachment; `Ok(None)` at the end.
    pub fn next_event(&mut self) -> Result<Option<DecodeEvent>, LogError> {
        match self {
            Input::Mcap(r) => r.next_event(),
            Input::Db3(r) => r.next_event(),
        }
    }
}

/// The storage files a rosbag2 `metadata.yaml` names: the `relative_file_paths` list (block
/// or flow style), else the `path:` of each `files` entry. Only this much YAML is read.
pub fn metadata_files(text: &str) -> Vec<String> {
    let unquote = |s: &str| s.trim().trim_matches(['"', '\'']).to_string();
    let mut out = Vec::new();
    let mut lines = text.lines().peekable();
    while let Some(line) = lines.next() {
        let Some(rest) = line.trim().strip_prefix("relative_file_paths:") else {
            continue;
        };
        let rest = rest.trim();
        if let Some(flow) = rest.strip_prefix('[') {
            let flow = flow.trim_end().trim_end_matches(']');
            out.extend(flow.split(',').map(unquote).filter(|s| !s.is_empty()));
        } else {
            while let Some(item) = lines.peek().and_then(|l| l.trim().strip_prefix("- ")) {
                out.push(unquote(item));
                lines.next();
            }
        }
        break;
    }
    if out.is_empty() {
        // `files: - path: NAME` entries (rosbag2 metadata version 5 and later).
        out = text
            .lines()
            .filter_map(|l| l.trim().strip_prefix("- path:"))
            .map(unquote)
            .collect();
    }
    out
}

/// The summary section of a seekable MCAP file (the bytes between the summary start and the
/// footer), or `None` when the file has no summary or is not a finished MCAP.
fn read_summary(f: &mut std::fs::File, path: &Path) -> Result<Option<Vec<u8>>, LogError> {
    use std::io::{Seek, SeekFrom};
    let io = |e: std::io::Error| LogError::Io {
        path: path.display().to_string(),
        source: e,
    };
    let len = f.metadata().map_err(io)?.len();
    // Footer record: opcode(1) + length(8) + summary_start(8) + summary_offset_start(8) +
    // crc(4), then the 8-byte magic.
    const FOOTER: u64 = 1 + 8 + 20 + 8;
    if len < FOOTER + 8 {
        return Ok(None);
    }
    f.seek(SeekFrom::Start(len - FOOTER)).map_err(io)?;
    let mut footer = [0u8; FOOTER as usize];
    f.read_exact(&mut footer).map_err(io)?;
    if footer[0] != op::FOOTER || &footer[29..] != mcap::MAGIC {
        return Ok(None);
    }
    let summary_start = u64::from_le_bytes(footer[9..17].try_into().unwrap_or_default());
    if summary_start == 0 || summary_start >= len - FOOTER {
        return Ok(None);
    }
    let summary_len = (len - FOOTER - summary_start) as usize;
    if summary_len > RECORD_LENGTH_LIMIT {
        return Ok(None);
    }
    f.seek(SeekFrom::Start(summary_start)).map_err(io)?;
    let mut summary = vec![0u8; summary_len];
    f.read_exact(&mut summary).map_err(io)?;
    Ok(Some(summary))
}

/// The records of a summary section, as (opcode, body); a broken record ends the walk.
fn summary_records(summary: &[u8]) -> impl Iterator<Item = (u8, &[u8])> {
    let mut pos = 0usize;
    std::iter::from_fn(move || {
        if pos + 9 > summary.len() {
            return None;
        }
        let opcode = summary[pos];
        let rec_len = u64::from_le_bytes(summary[pos + 1..pos + 9].try_into().unwrap_or_default());
        let end = (pos as u64 + 9).saturating_add(rec_len);
        if end > summary.len() as u64 {
            return None;
        }
        let body = &summary[pos + 9..end as usize];
        pos = end as usize;
        Some((opcode, body))
    })
}

/// The topics that the summary of a seekable MCAP file declares; `None` without a summary.
pub fn summary_topics(path: &Path) -> Result<Option<Vec<String>>, LogError> {
    let mut f = std::fs::File::open(path).map_err(|e| LogError::Io {
        path: path.display().to_string(),
        source: e,
    })?;
    let Some(summary) = read_summary(&mut f, path)? else {
        return Ok(None);
    };
    let topics = summary_records(&summary)
        .filter(|(opcode, body)| {
            *opcode == op::CHANNEL && super::mcap_bounds::lengths_fit(*opcode, body)
        })
        .filter_map(|(opcode, body)| match mcap::parse_record(opcode, body) {
            Ok(Record::Channel(ch)) => Some(ch.topic),
            _ => None,
        })
        .collect();
    Ok(Some(topics))
}

/// Finds an attachment by name through the summary section of a seekable MCAP file,
/// without reading the data section. `Ok(None)` when the file has no such attachment or no
/// attachment index.
pub fn find_attachment(path: &Path, name: &str) -> Result<Option<Vec<u8>>, LogError> {
    use std::io::{Seek, SeekFrom};
    let io = |e: std::io::Error| LogError::Io {
        path: path.display().to_string(),
        source: e,
    };
    let mut f = std::fs::File::open(path).map_err(io)?;
    let Some(summary) = read_summary(&mut f, path)? else {
        return Ok(None);
    };
    for (opcode, body) in summary_records(&summary) {
        if opcode != op::ATTACHMENT_INDEX || !super::mcap_bounds::lengths_fit(opcode, body) {
            continue;
        }
        let Ok(Record::AttachmentIndex(index)) = mcap::parse_record(opcode, body) else {
            continue;
        };
        if index.name != name || index.length > RECORD_LENGTH_LIMIT as u64 {
            continue;
        }
        f.seek(SeekFrom::Start(index.offset)).map_err(io)?;
        let mut rec = vec![0u8; index.length as usize];
        f.read_exact(&mut rec).map_err(io)?;
        if rec.len() < 9 {
            return Ok(None);
        }
        let mcap_err = |e: McapError| LogError::Mcap {
            path: path.display().to_string(),
            offset: index.offset,
            messages_read: 0,
            source: e,
        };
        if !super::mcap_bounds::lengths_fit(rec[0], &rec[9..]) {
            return Err(mcap_err(McapError::UnexpectedEoc));
        }
        if let Record::Attachment { data, .. } =
            mcap::parse_record(rec[0], &rec[9..]).map_err(mcap_err)?
        {
            return Ok(Some(data.into_owned()));
        }
    }
    Ok(None)
}

/// Every input of a drive, merged in log-time order (a k-way merge with one pending message
/// per input). Attachments are passed through as they come.
///
/// When an input breaks (truncated, corrupt), the messages already read from every input
/// are still returned, the other inputs are read to their end, and then the first error
/// ends the stream.
pub struct MergedReader {
    inputs: Vec<Input>,
    pending: Vec<Option<RawMessage>>,
    primed: bool,
    attachments: Vec<(String, Vec<u8>)>,
    /// The first error of any input, returned once every readable message is out.
    error: Option<LogError>,
}

impl MergedReader {
    pub fn new(inputs: Vec<Input>) -> Self {
        let n = inputs.len();
        Self {
            inputs,
            pending: (0..n).map(|_| None).collect(),
            primed: false,
            attachments: Vec::new(),
            error: None,
        }
    }

    /// The inputs' sources.
    pub fn sources(&self) -> Vec<&Source> {
        self.inputs.iter().map(Input::source).collect()
    }

    /// Attachments seen so far (name, bytes).
    pub fn attachments(&self) -> &[(String, Vec<u8>)] {
        &self.attachments
    }

    /// Reads input `i` up to its next message. An error is kept for later, so the message
    /// that was just taken from this input is not lost with it.
    fn refill(&mut self, i: usize) {
        while self.pending[i].is_none() {
            match self.inputs[i].next_event() {
                Ok(None) => break,
                Ok(Some(DecodeEvent::Message(m))) => self.pending[i] = Some(m),
                Ok(Some(DecodeEvent::Attachment { name, data })) => {
                    self.attachments.push((name, data))
                }
                Ok(Some(DecodeEvent::NeedData(_))) => {}
                Err(e) => {
                    if self.error.is_none() {
                        self.error = Some(e);
                    }
                    break;
                }
            }
        }
    }

    /// Reads until the first message of every input is known (so attachments written at the
    /// start are seen). Fails only when an input broke before any message could be read.
    pub fn prime(&mut self) -> Result<(), LogError> {
        if !self.primed {
            self.primed = true;
            for i in 0..self.inputs.len() {
                self.refill(i);
            }
        }
        if self.pending.iter().all(Option::is_none) {
            if let Some(e) = self.error.take() {
                return Err(e);
            }
        }
        Ok(())
    }

    /// The next message in log-time order across inputs.
    pub fn next_message(&mut self) -> Result<Option<RawMessage>, LogError> {
        self.prime()?;
        let next = self
            .pending
            .iter()
            .enumerate()
            .filter_map(|(i, m)| m.as_ref().map(|m| (m.log_time_ns, i)))
            .min();
        let Some((_, i)) = next else {
            return match self.error.take() {
                Some(e) => Err(e),
                None => Ok(None),
            };
        };
        let out = self.pending[i].take();
        self.refill(i);
        Ok(out)
    }
}
