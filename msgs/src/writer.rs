//! MCAP log writing in ROS 2 encoding, for every log magsim writes (runs, estimates,
//! maps' companions, views).
//!
//! [`LogWriter`] writes to a temporary file beside the requested one and renames it
//! into place only in [`LogWriter::finish`]; dropped unfinished (an error, a panic, an
//! interrupted run), it removes the temporary file, so a reader never finds a half
//! log under the requested name (see [`crate::atomic`]).

use std::collections::BTreeMap;
use std::fs::File;
use std::io::BufWriter;
use std::path::{Path, PathBuf};

use crate::atomic::{register, temporary_path, unregister};
use crate::error::{Error, Result};
use crate::RosMessage;

/// An MCAP writer for the log contract's typed topics.
pub struct LogWriter {
    writer: Option<mcap::Writer<BufWriter<File>>>,
    schemas: BTreeMap<&'static str, u16>,
    channels: BTreeMap<String, (u16, &'static str, u32)>,
    tmp_path: PathBuf,
    path: PathBuf,
    buf: Vec<u8>,
}

impl LogWriter {
    /// Start a log that will be `path` once finished.
    pub fn create(path: &Path) -> Result<Self> {
        let tmp_path = temporary_path(path);
        let file = File::create(&tmp_path).map_err(|source| Error::Io {
            path: path.into(),
            source,
        })?;
        register(&tmp_path);
        let writer = mcap::WriteOptions::new()
            .profile("ros2")
            .library(concat!("magsim ", env!("CARGO_PKG_VERSION")))
            .compression(Some(mcap::Compression::Zstd))
            .compression_level(1)
            // Single-threaded zstd: its output must not depend on the core count.
            .compression_threads(0)
            .create(BufWriter::with_capacity(1 << 20, file))
            .map_err(|e| log_error(path, e))?;
        Ok(Self {
            writer: Some(writer),
            schemas: BTreeMap::new(),
            channels: BTreeMap::new(),
            tmp_path,
            path: path.into(),
            buf: Vec::with_capacity(512),
        })
    }

    fn writer(&mut self) -> &mut mcap::Writer<BufWriter<File>> {
        self.writer.as_mut().expect("the writer lives until finish")
    }

    /// Register `topic` with message type `M` (idempotent).
    pub fn channel<M: RosMessage>(&mut self, topic: &str) -> Result<u16> {
        if let Some(&(id, ty, _)) = self.channels.get(topic) {
            if ty != M::SCHEMA.name {
                return Err(Error::Log {
                    path: self.path.clone(),
                    message: format!("topic {topic} registered twice with different types"),
                });
            }
            return Ok(id);
        }
        let schema_id = match self.schemas.get(M::SCHEMA.name) {
            Some(&id) => id,
            None => {
                let id = self
                    .writer()
                    .add_schema(M::SCHEMA.name, "ros2msg", M::SCHEMA.text.as_bytes())
                    .map_err(|e| log_error(&self.path, e))?;
                self.schemas.insert(M::SCHEMA.name, id);
                id
            }
        };
        let id = self
            .writer()
            .add_channel(schema_id, topic, "cdr", &BTreeMap::new())
            .map_err(|e| log_error(&self.path, e))?;
        self.channels
            .insert(topic.to_string(), (id, M::SCHEMA.name, 0));
        Ok(id)
    }

    /// Write one message at `t_ns` (log and publish time, ns since the run's start).
    pub fn write<M: RosMessage>(&mut self, topic: &str, t_ns: u64, msg: &M) -> Result<()> {
        let id = self.channel::<M>(topic)?;
        let entry = self.channels.get_mut(topic).expect("registered above");
        let sequence = entry.2;
        entry.2 += 1;
        let mut buf = std::mem::take(&mut self.buf);
        crate::encode_into(msg, &mut buf);
        let header = mcap::records::MessageHeader {
            channel_id: id,
            sequence,
            log_time: t_ns,
            publish_time: t_ns,
        };
        let result = self
            .writer()
            .write_to_known_channel(&header, &buf)
            .map_err(|e| log_error(&self.path, e));
        self.buf = buf;
        result
    }

    pub fn attach(&mut self, name: &str, media_type: &str, data: &[u8]) -> Result<()> {
        let attachment = mcap::Attachment {
            log_time: 0,
            create_time: 0,
            name: name.into(),
            media_type: media_type.into(),
            data: std::borrow::Cow::Borrowed(data),
        };
        self.writer()
            .attach(&attachment)
            .map_err(|e| log_error(&self.path, e))
    }

    pub fn metadata(&mut self, name: &str, entries: BTreeMap<String, String>) -> Result<()> {
        let record = mcap::records::Metadata {
            name: name.into(),
            metadata: entries,
        };
        self.writer()
            .write_metadata(&record)
            .map_err(|e| log_error(&self.path, e))
    }

    /// Write the summary, flush, and move the file to its requested name.
    pub fn finish(mut self) -> Result<PathBuf> {
        let writer = self.writer.take().expect("finish is called once");
        let result = (|| -> Result<()> {
            let mut writer = writer;
            writer.finish().map_err(|e| log_error(&self.path, e))?;
            let buffered = writer.into_inner();
            let file = buffered.into_inner().map_err(|e| Error::Io {
                path: self.path.clone(),
                source: e.into_error(),
            })?;
            file.sync_all().map_err(|source| Error::Io {
                path: self.path.clone(),
                source,
            })?;
            drop(file);
            std::fs::rename(&self.tmp_path, &self.path).map_err(|source| Error::Io {
                path: self.path.clone(),
                source,
            })
        })();
        if result.is_err() {
            // Failed at the last step (say, the name is taken by a folder): leave no
            // temporary file behind either.
            let _ = std::fs::remove_file(&self.tmp_path);
        }
        unregister(&self.tmp_path);
        result.map(|()| self.path.clone())
    }
}

impl Drop for LogWriter {
    fn drop(&mut self) {
        if self.writer.is_some() {
            // Unfinished: leave nothing behind.
            self.writer = None;
            let _ = std::fs::remove_file(&self.tmp_path);
            unregister(&self.tmp_path);
        }
    }
}

fn log_error(path: &Path, e: mcap::McapError) -> Error {
    match e {
        mcap::McapError::Io(source) => Error::Io {
            path: path.into(),
            source,
        },
        other => Error::Log {
            path: path.into(),
            message: other.to_string(),
        },
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_failed_rename_leaves_no_temporary_file() {
        let dir = std::env::temp_dir().join(format!("magsim-log-test-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        // The requested name is taken by a non-empty folder: the final rename fails.
        let target = dir.join("taken.mcap");
        std::fs::create_dir_all(target.join("inside")).unwrap();
        let log = LogWriter::create(&target).unwrap();
        assert!(log.finish().is_err());
        let left: Vec<_> = std::fs::read_dir(&dir)
            .unwrap()
            .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
            .collect();
        std::fs::remove_dir_all(&dir).unwrap();
        assert_eq!(
            left,
            vec!["taken.mcap".to_string()],
            "only the folder remains"
        );
    }
}
