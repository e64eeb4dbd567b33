//! Reading a recording back, whole or cut short.
//!
//! A recording whose writer was killed (SIGKILL, power loss) has no summary
//! and no footer, and its last chunk may be half written: the mcap readers
//! that seek refuse it. [`Readout::of`] reads it front to back instead and
//! keeps everything up to the last whole record, saying where it ended
//! ([`End`]); the writer closes a chunk at least once a second
//! ([`crate::CHUNK_PERIOD`]), so that is all but the last second.
//! [`recover`] writes what was readable as a whole, indexed MCAP.

use std::collections::{BTreeMap, HashMap};
use std::path::{Path, PathBuf};

use mcap::read::{ChunkFlattener, Options};
use mcap::records::Record;

/// Why a recording could not be read at all.
#[derive(Debug, thiserror::Error)]
pub enum ReadError {
    /// The file could not be read.
    #[error("cannot read {path}: {source}")]
    Io {
        /// The file.
        path: PathBuf,
        /// Why.
        source: std::io::Error,
    },
    /// The file does not start as an MCAP file does.
    #[error("{path} is not an MCAP recording: {reason}")]
    NotMcap {
        /// The file.
        path: PathBuf,
        /// What the reader said.
        reason: String,
    },
}

/// Where the readable part of a recording ended.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum End {
    /// The file is whole: its data section ended as a finished file's does.
    Complete,
    /// The writer stopped before finishing (a crash): the records after the
    /// last whole one are lost.
    Truncated {
        /// The messages read before the cut.
        messages_before: usize,
        /// Log time of the last message read, ns (0: none).
        last_log_time: u64,
        /// What the reader met where the file stops making sense.
        reason: String,
    },
}

/// A schema as recorded.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Schema {
    /// Its name (`ptgc.v1.Envelope`, `foxglove.SceneUpdate`, …).
    pub name: String,
    /// Its encoding (`protobuf`, `jsonschema`).
    pub encoding: String,
    /// The schema itself.
    pub data: Vec<u8>,
}

/// A channel as recorded.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Channel {
    /// The topic.
    pub topic: String,
    /// The schema's id (0: none).
    pub schema_id: u16,
    /// The messages' encoding.
    pub message_encoding: String,
}

/// One recorded message.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Message {
    /// The channel's id.
    pub channel_id: u16,
    /// Sequence on its channel.
    pub sequence: u32,
    /// When it was recorded, ns since the UNIX epoch.
    pub log_time: u64,
    /// When it was published (as recorded), ns.
    pub publish_time: u64,
    /// The bytes.
    pub data: Vec<u8>,
}

/// An attachment (a file the recording carries, such as its road).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Attachment {
    /// Its name.
    pub name: String,
    /// Its media type.
    pub media_type: String,
    /// When it was attached, ns.
    pub log_time: u64,
    /// The bytes.
    pub data: Vec<u8>,
}

/// Everything readable in a recording, in file order.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Readout {
    /// The file.
    pub path: PathBuf,
    /// Schemas by id.
    pub schemas: BTreeMap<u16, Schema>,
    /// Channels by id.
    pub channels: BTreeMap<u16, Channel>,
    /// Metadata records by name (a name recorded twice keeps the last).
    pub metadata: BTreeMap<String, BTreeMap<String, String>>,
    /// Attachments, in order.
    pub attachments: Vec<Attachment>,
    /// Messages, in file order.
    pub messages: Vec<Message>,
    /// Whether the file was whole.
    pub end: End,
}

impl Readout {
    /// Reads `path` front to back, keeping what was whole where it was cut.
    pub fn of(path: &Path) -> Result<Self, ReadError> {
        let bytes = std::fs::read(path).map_err(|source| ReadError::Io {
            path: path.to_owned(),
            source,
        })?;
        Self::from_bytes(path, &bytes)
    }

    /// Reads `bytes` (the file `path`).
    pub fn from_bytes(path: &Path, bytes: &[u8]) -> Result<Self, ReadError> {
        let not_mcap = |reason: String| ReadError::NotMcap {
            path: path.to_owned(),
            reason,
        };
        if !bytes.starts_with(mcap::MAGIC) {
            return Err(not_mcap("it does not begin with MCAP's magic bytes".into()));
        }
        let records = ChunkFlattener::new_with_options(bytes, Options::IgnoreEndMagic.into())
            .map_err(|e| not_mcap(e.to_string()))?;
        let mut readout = Self {
            path: path.to_owned(),
            schemas: BTreeMap::new(),
            channels: BTreeMap::new(),
            metadata: BTreeMap::new(),
            attachments: Vec::new(),
            messages: Vec::new(),
            end: End::Complete,
        };
        let mut ended = false;
        for record in records {
            match record {
                Ok(Record::DataEnd(_)) => {
                    ended = true;
                    break;
                }
                Ok(record) => readout.take(record),
                Err(e) => {
                    readout.end = readout.truncated(e.to_string());
                    return Ok(readout);
                }
            }
        }
        if !ended {
            readout.end = readout.truncated("the file ends before its data section does".into());
        }
        Ok(readout)
    }

    fn truncated(&self, reason: String) -> End {
        End::Truncated {
            messages_before: self.messages.len(),
            last_log_time: self.messages.last().map_or(0, |m| m.log_time),
            reason,
        }
    }

    fn take(&mut self, record: Record<'_>) {
        match record {
            Record::Schema { header, data } => {
                self.schemas.insert(
                    header.id,
                    Schema {
                        name: header.name,
                        encoding: header.encoding,
                        data: data.into_owned(),
                    },
                );
            }
            Record::Channel(channel) => {
                self.channels.insert(
                    channel.id,
                    Channel {
                        topic: channel.topic,
                        schema_id: channel.schema_id,
                        message_encoding: channel.message_encoding,
                    },
                );
            }
            Record::Message { header, data } => self.messages.push(Message {
                channel_id: header.channel_id,
                sequence: header.sequence,
                log_time: header.log_time,
                publish_time: header.publish_time,
                data: data.into_owned(),
            }),
            Record::Metadata(metadata) => {
                self.metadata.insert(metadata.name, metadata.metadata);
            }
            Record::Attachment { header, data, .. } => self.attachments.push(Attachment {
                name: header.name,
                media_type: header.media_type,
                log_time: header.log_time,
                data: data.into_owned(),
            }),
            _ => {}
        }
    }

    /// The topic of channel `id`, if it was recorded.
    pub fn topic(&self, id: u16) -> Option<&str> {
        self.channels.get(&id).map(|c| c.topic.as_str())
    }

    /// The messages on `topic`, in file order.
    pub fn on_topic<'a>(&'a self, topic: &'a str) -> impl Iterator<Item = &'a Message> + 'a {
        let ids: Vec<u16> = self
            .channels
            .iter()
            .filter(|(_, c)| c.topic == topic)
            .map(|(id, _)| *id)
            .collect();
        self.messages
            .iter()
            .filter(move |m| ids.contains(&m.channel_id))
    }

    /// Messages per topic, in the order the topics first appear.
    pub fn counts(&self) -> Vec<(String, u64)> {
        let mut counts: Vec<(String, u64)> = Vec::new();
        for message in &self.messages {
            let topic = self.topic(message.channel_id).unwrap_or("?");
            match counts.iter_mut().find(|(t, _)| t == topic) {
                Some((_, n)) => *n += 1,
                None => counts.push((topic.to_owned(), 1)),
            }
        }
        counts
    }
}

/// Why a recording could not be recovered.
#[derive(Debug, thiserror::Error)]
pub enum RecoverError {
    /// The damaged file could not be read.
    #[error(transparent)]
    Read(#[from] ReadError),
    /// The new file could not be written.
    #[error(transparent)]
    Write(#[from] crate::RecordError),
    /// A message names a channel the file never declared.
    #[error("{path}: a message on channel {channel}, which the file never declares")]
    UnknownChannel {
        /// The damaged file.
        path: PathBuf,
        /// The channel id.
        channel: u16,
    },
}

/// Rewrites what is readable of `damaged` as a whole, indexed MCAP at
/// `out`: the same schemas, channels, metadata, attachments and messages.
/// Returns the readout of `damaged` (its [`End`] says what was lost).
pub fn recover(damaged: &Path, out: &Path) -> Result<Readout, RecoverError> {
    let readout = Readout::of(damaged)?;
    let mut recorder = crate::Recorder::create(out)?;
    for (name, entries) in &readout.metadata {
        let entries: Vec<(String, String)> = entries
            .iter()
            .map(|(k, v)| (k.clone(), v.clone()))
            .collect();
        recorder.metadata(name, &entries)?;
    }
    for attachment in &readout.attachments {
        recorder.attach(
            &attachment.name,
            &attachment.media_type,
            attachment.log_time,
            &attachment.data,
        )?;
    }
    let mut ids: HashMap<u16, u16> = HashMap::new();
    for message in &readout.messages {
        let id = match ids.get(&message.channel_id) {
            Some(id) => *id,
            None => {
                let channel = readout.channels.get(&message.channel_id).ok_or(
                    RecoverError::UnknownChannel {
                        path: damaged.to_owned(),
                        channel: message.channel_id,
                    },
                )?;
                let schema = readout.schemas.get(&channel.schema_id);
                let id = recorder.channel(
                    &channel.topic,
                    schema.map(|s| (s.name.as_str(), s.encoding.as_str(), s.data.as_slice())),
                    &channel.message_encoding,
                )?;
                ids.insert(message.channel_id, id);
                id
            }
        };
        let topic = &readout.channels[&message.channel_id].topic;
        recorder.write(topic, id, message.log_time, &message.data)?;
    }
    recorder.finish()?;
    Ok(readout)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::{CHUNK_PERIOD, Recorder};

    fn write_some(recorder: &mut Recorder, from: u64, n: u64) {
        for i in from..from + n {
            recorder
                .protocol("teleop/car1/cmd", 1_000 + i, &i.to_le_bytes())
                .unwrap();
        }
    }

    #[test]
    fn a_killed_writer_leaves_every_chunk_it_closed_readable() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("killed.mcap");
        let mut recorder = Recorder::create(&path).unwrap();
        recorder
            .metadata("ptgc.test", &[("k".into(), "v".into())])
            .unwrap();
        write_some(&mut recorder, 0, 3);
        std::thread::sleep(CHUNK_PERIOD + std::time::Duration::from_millis(50));
        // The chunk has been open for a period: this message closes it.
        write_some(&mut recorder, 3, 1);
        write_some(&mut recorder, 4, 5);
        // What is on disk now is what a SIGKILL would leave.
        let on_disk = std::fs::read(&path).unwrap();
        let readout = Readout::from_bytes(&path, &on_disk).unwrap();
        assert_eq!(readout.messages.len(), 4, "{:?}", readout.end);
        assert!(matches!(
            readout.end,
            End::Truncated {
                messages_before: 4,
                last_log_time: 1_003,
                ..
            }
        ));
        assert_eq!(readout.metadata["ptgc.test"]["k"], "v");
        assert_eq!(readout.counts(), vec![("teleop/car1/cmd".to_owned(), 4)]);
        drop(recorder.finish().unwrap());
        let whole = Readout::of(&path).unwrap();
        assert_eq!(whole.end, End::Complete);
        assert_eq!(whole.messages.len(), 9);
    }

    #[test]
    fn recover_rewrites_a_cut_file_whole_and_indexed() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("cut.mcap");
        let mut recorder = Recorder::create(&path).unwrap();
        recorder
            .metadata("ptgc.vehicle", &[("road_sha256".into(), "ab".into())])
            .unwrap();
        recorder
            .attach("road.toml", "application/toml", 7, b"[road]")
            .unwrap();
        for chunk in 0..4 {
            write_some(&mut recorder, chunk * 100, 50);
            // Metadata between messages closes the chunk, as the period does.
            recorder
                .metadata(&format!("ptgc.mark{chunk}"), &[])
                .unwrap();
        }
        recorder.finish().unwrap();
        let bytes = std::fs::read(&path).unwrap();
        let whole = mcap::Summary::read(&bytes).unwrap().unwrap();
        assert_eq!(whole.chunk_indexes.len(), 4);
        // Cut inside the third chunk.
        let cut = whole.chunk_indexes[2].chunk_start_offset as usize + 40;
        let cut_path = dir.path().join("cut-short.mcap");
        std::fs::write(&cut_path, &bytes[..cut]).unwrap();
        assert!(
            mcap::Summary::read(&std::fs::read(&cut_path).unwrap())
                .ok()
                .flatten()
                .is_none(),
            "a cut file has no summary to seek with"
        );

        let out = dir.path().join("recovered.mcap");
        let damaged = recover(&cut_path, &out).unwrap();
        assert!(matches!(damaged.end, End::Truncated { .. }));
        let kept = damaged.messages.len();
        assert_eq!(kept, 100, "the two whole chunks");

        let recovered = std::fs::read(&out).unwrap();
        let summary = mcap::Summary::read(&recovered).unwrap().expect("a summary");
        let stats = summary.stats.expect("statistics");
        assert_eq!(stats.message_count, kept as u64);
        assert_eq!(stats.attachment_count, 1);
        assert!(!summary.chunk_indexes.is_empty());
        let again = Readout::of(&out).unwrap();
        assert_eq!(again.end, End::Complete);
        assert_eq!(again.messages, damaged.messages);
        assert_eq!(again.metadata["ptgc.vehicle"]["road_sha256"], "ab");
        assert_eq!(again.attachments[0].data, b"[road]");
    }

    #[test]
    fn a_file_that_is_not_a_recording_is_refused_by_name() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("notes.txt");
        std::fs::write(&path, "not a recording").unwrap();
        let e = Readout::of(&path).unwrap_err();
        assert!(
            e.to_string().contains("notes.txt is not an MCAP recording"),
            "{e}"
        );
        let e = Readout::of(&dir.path().join("absent.mcap")).unwrap_err();
        assert!(e.to_string().contains("cannot read"), "{e}");
    }
}
